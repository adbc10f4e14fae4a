"""The program file: a gait or a leap program as JSON (a search's ``best.json``, an evaluation's report).

A gait program file holds ``"pmtg"``: the leg offsets and the gait program (``leg_offsets``,
``gait``), and optionally the PMTG ranges it runs in (``residual``, ``height``, ``frequency``). A
leap program file holds these and ``"leap"``: the family (``family``, the fields of
:class:`~agile_newton.leap_program.LeapFamily`), the program (``theta``), its numbers' names
(``layout``) and its decoding (``program``); and the options of the search that wrote it
(``"search"``), of which :func:`prior_config` reads ``lidar_edge``. :func:`pmtg_data` and
:func:`leap_data` write these parts, :func:`load_program`, :func:`load_leap` and
:func:`prior_config` read them. A file that is missing, is not a program file or holds a number
that is not finite is refused with one :class:`~agile_newton.errors.CheckpointError`.

:func:`with_ranges` moves a gait into other PMTG ranges with its joint targets kept.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from agile_newton.errors import CheckpointError
from agile_newton.leap_program import LeapFamily, LeapPrior, describe
from agile_newton.pmtg import PMTGConfig

__all__ = [
    "leap_data",
    "load_leap",
    "load_program",
    "pmtg_data",
    "prior_config",
    "read_program_file",
    "with_ranges",
]


def _nonfinite(obj: Any, prefix: str) -> list[str]:
    """Dotted names of the numbers in ``obj`` (JSON data) that are NaN or infinite."""
    if isinstance(obj, bool):
        return []
    if isinstance(obj, (int, float)):
        return [] if math.isfinite(obj) else [prefix]
    if isinstance(obj, Mapping):
        return [name for key, value in obj.items() for name in _nonfinite(value, f"{prefix}.{key}")]
    if isinstance(obj, (list, tuple)):
        bad = [name for i, value in enumerate(obj) for name in _nonfinite(value, f"{prefix}[{i}]")]
        return [prefix] if bad else []  # a list once, not each of its numbers
    return []


def read_program_file(path: str | Path, *, what: str = "program file") -> dict:
    """The JSON of program file ``path``, its programs' numbers checked finite.

    Raises:
        CheckpointError: The file cannot be read, is not JSON, or holds a NaN or an infinity in
            its ``"pmtg"`` or ``"leap"`` (the gait, the ranges, the family or the program).
    """
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise CheckpointError(f"cannot read {path}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise CheckpointError(f"{path} is not a {what} (not JSON: {exc})") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"{path} is not a {what} (not a JSON object)")
    bad = [name for key in ("pmtg", "leap") if key in data for name in _nonfinite(data[key], key)]
    if bad:
        raise CheckpointError(
            f"{path} holds numbers that are not finite (NaN or infinite) in {', '.join(bad)}: "
            "refused as a program"
        )
    return data


def load_program(path: str | Path) -> PMTGConfig:
    """The PMTG settings of a gait program file (its leg offsets and gait; the default ranges).

    Raises:
        CheckpointError: The file is missing, is not a program file or holds non-finite numbers.
    """
    data = read_program_file(path, what="gait program file")
    try:
        pmtg = data["pmtg"]
        return PMTGConfig(leg_offsets=tuple(pmtg["leg_offsets"]), gait=tuple(float(v) for v in pmtg["gait"]))
    except (ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"{path} is not a gait program file ({exc})") from None


def load_leap(path: str | Path) -> tuple[PMTGConfig, LeapFamily, np.ndarray, dict]:
    """The gait, the family and the program of a leap program file (a leap search's ``best.json``).

    Returns:
        ``(gait, family, theta, data)``: the file's whole content last.

    Raises:
        CheckpointError: The file is missing, is not a leap program file or holds non-finite numbers.
    """
    gait = load_program(path)
    data = read_program_file(path, what="leap program file")
    try:
        pmtg = data["pmtg"]
        gait = dataclasses.replace(
            gait,
            residual=float(pmtg.get("residual", gait.residual)),
            height=tuple(pmtg.get("height", gait.height)),
            frequency=tuple(pmtg.get("frequency", gait.frequency)),
        )
        leap = data["leap"]
        family = LeapFamily(**{k: tuple(v) if isinstance(v, list) else v for k, v in leap["family"].items()})
        theta = np.asarray(leap["theta"], dtype=np.float64)
        family.decode(theta)
    except (ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"{path} is not a leap program file ({exc})") from None
    return gait, family, theta, data


def prior_config(path: str | Path) -> PMTGConfig:
    """The PMTG settings that run the leap program of file ``path`` under a policy.

    The file's gait, PMTG ranges and leg offsets, with the program as
    :attr:`~agile_newton.pmtg.PMTGConfig.leap`: in a :class:`~agile_newton.env.MentorEnv` of these
    settings a zero action runs the program as the leap search runs it: a program searched on the
    LiDAR's edge (``--lidar-edge``) reads it there too
    (:attr:`~agile_newton.leap_program.LeapPrior.lidar_edge`).

    Raises:
        CheckpointError: The file is missing, is not a leap program file or holds non-finite numbers.
    """
    gait, family, theta, data = load_leap(path)
    search = data.get("search", {})
    lidar_edge = bool(search.get("lidar_edge", False)) if isinstance(search, dict) else False
    prior = LeapPrior(family=family, theta=tuple(float(v) for v in theta), lidar_edge=lidar_edge)
    return dataclasses.replace(gait, leap=prior)


def with_ranges(
    gait: PMTGConfig,
    *,
    residual: float | None,
    height: tuple[float, float] | None,
    frequency: tuple[float, float] | None = None,
) -> PMTGConfig:
    """``gait`` with other PMTG ranges and its program moved so that its joint targets stay the same.

    The residual numbers scale by ``old / new`` residual, the height and the frequency numbers map
    the same height and frequency into the new ranges; the program's other numbers keep their
    values. The targets stay the same wherever the gait's residual sums ``c + a cos + b sin`` were
    within [-1, 1]; where the old range clipped them, the wider one lets more through.

    Raises:
        ValueError: A range does not hold the gait's value (the numbers would leave [-1, 1]).
    """
    program = np.asarray(gait.gait, dtype=np.float64)
    changes = {}
    if frequency is not None:
        (lo, hi), (new_lo, new_hi) = gait.frequency, frequency
        f = lo + 0.5 * (program[0] + 1.0) * (hi - lo)
        if not new_lo <= f <= new_hi or not 0.0 < new_lo < new_hi:
            raise ValueError(
                f"--frequency must hold the gait's frequency {f:.3f} Hz, got {new_lo:g} {new_hi:g}"
            )
        program[0] = 2.0 * (f - new_lo) / (new_hi - new_lo) - 1.0
        changes["frequency"] = (float(new_lo), float(new_hi))
    if residual is not None:
        if not residual >= gait.residual:
            raise ValueError(
                f"--residual must be at least the gait's {gait.residual:g} rad, got {residual:g}"
            )
        program[3:] *= gait.residual / residual
        changes["residual"] = residual
    if height is not None:
        (lo, hi), (new_lo, new_hi) = gait.height, height
        h = lo + 0.5 * (program[2] + 1.0) * (hi - lo)
        if not new_lo <= h <= new_hi or not new_lo < new_hi:
            raise ValueError(f"--height must hold the gait's height {h:.3f}, got {new_lo:g} {new_hi:g}")
        program[2] = 2.0 * (h - new_lo) / (new_hi - new_lo) - 1.0
        changes["height"] = (float(new_lo), float(new_hi))
    return dataclasses.replace(gait, gait=tuple(float(v) for v in program), **changes)


def pmtg_data(gait: PMTGConfig) -> dict:
    """A program file's ``"pmtg"``: the leg offsets, the gait and the PMTG ranges of ``gait``."""
    return {
        "leg_offsets": list(gait.leg_offsets),
        "gait": [float(v) for v in gait.gait],
        "residual": gait.residual,
        "height": list(gait.height),
        "frequency": list(gait.frequency),
    }


def leap_data(family: LeapFamily, theta: np.ndarray) -> dict:
    """A program file's ``"leap"``: the family, the names of its numbers, the program and its decoding."""
    return {
        "family": dataclasses.asdict(family),
        "layout": family.layout(),
        "theta": [float(v) for v in theta],
        "program": describe(family, theta),
    }
