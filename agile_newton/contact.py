"""Contact materials of the robot's and the course's shapes, and how they reach MuJoCo.

``SolverMuJoCo`` turns each Newton shape into a MuJoCo geom with ``friction = (mu,
mu_torsional, mu_rolling)``. MuJoCo (default ``priority`` and ``solmix``) gives a contact
between two geoms the element-wise **maximum** of their frictions. PyBullet, where the paper's
results come from, **multiplies** the two lateral frictions: its A1 links have the default 0.5
and its plane 1.0, so a foot on the ground sees 0.5. With the maximum rule, the same 0.5 needs
both sides at 0.5 (or one at 0.5 and the other lower); the defaults here do that.

The A1 contacts are three-dimensional (MuJoCo ``condim = 3``: normal plus two sliding
directions), so ``mu_torsional`` and ``mu_rolling`` take no part, as in PyBullet, whose
spinning and rolling frictions default to zero.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable

import newton


@dataclasses.dataclass(frozen=True, kw_only=True)
class ContactMaterial:
    """Friction of a group of shapes (the robot's, or the course's)."""

    mu: float = 0.5
    """Sliding (Coulomb) friction coefficient [-]. A contact sees the larger of its two shapes'."""
    mu_torsional: float = 0.005
    """Torsional friction [m]; used only by contacts with ``condim >= 4`` (not the A1's)."""
    mu_rolling: float = 0.0001
    """Rolling friction [m]; used only by contacts with ``condim = 6`` (not the A1's)."""

    def validate(self) -> None:
        """Raise ``ValueError`` if a coefficient is negative or not finite."""
        for name in ("mu", "mu_torsional", "mu_rolling"):
            value = getattr(self, name)
            if not 0.0 <= value < float("inf"):
                raise ValueError(f"ContactMaterial.{name} must be finite and >= 0, got {value!r}")


def effective_friction(a: ContactMaterial, b: ContactMaterial) -> float:
    """Sliding friction of a contact between a shape of material ``a`` and one of ``b`` in MuJoCo."""
    return max(a.mu, b.mu)


def set_shape_material(
    builder: newton.ModelBuilder, shapes: Iterable[int], material: ContactMaterial
) -> None:
    """Give the ``shapes`` of ``builder`` (shape indices) the friction of ``material``."""
    material.validate()
    for shape in shapes:
        builder.shape_material_mu[shape] = material.mu
        builder.shape_material_mu_torsional[shape] = material.mu_torsional
        builder.shape_material_mu_rolling[shape] = material.mu_rolling
