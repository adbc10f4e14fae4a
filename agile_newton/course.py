"""The gap and hurdle course: scene description, model building and per-world layout.

A course is a set of static, axis-aligned boxes in the course frame: +x along the run,
+y to the left, +z up, the course top surface at z = 0. The robot starts near x = 0 and
runs along +x over a course 6 m long and 2 m wide, with ground run-out before and after
it. The gap spans x in [gap_start, gap_start + gap_size] and has nothing under it. The
hurdle course puts a thin wall at the centre of its gap, its top at the hurdle height.

Scenes are stored as USD files (``scenes/gap.usda`` and ``scenes/hurdle.usda``, written
by ``python -m scenes.make_scenes``): the course root prim carries the ``agile:*``
attributes named below, and each box is a ``UsdGeom.Cube`` with an ``agile:role``.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
from collections.abc import Sequence
from pathlib import Path

import newton
import numpy as np
import warp as wp

from kernels.course import ROLE_AFTER, ROLE_BEFORE, ROLE_HURDLE, course_world_frames, layout_course

COURSE_LENGTH = 6.0
"""Course length along x [m], from the start at x = 0."""
COURSE_WIDTH = 2.0
"""Course width along y [m], centred on y = 0."""
RUNOUT_START_X = -1.0
"""Where the ground before the gap begins [m], 1 m behind the start."""
RUNOUT_END_X = 8.0
"""Where the ground after the gap ends [m], 2 m beyond the course end."""
GROUND_THICKNESS = 0.5
"""Thickness of the ground boxes below the course surface [m]."""
HURDLE_THICKNESS = 0.1
"""Hurdle wall thickness along x [m]."""
HURDLE_BOTTOM_Z = -1.0
"""Bottom of the hurdle wall [m]; it extends this far below the course surface."""
MIN_GAP_START = 0.5
"""Smallest gap start [m]: the robot starts at x = 0 with its feet within 0.25 m of it."""
GAP_START = 2.0
"""Default gap start [m] (the paper's stage 1)."""
GAP_SIZE = {"gap": 0.9, "hurdle": 0.45}
"""Default gap size of each course [m]."""
HURDLE_HEIGHT = 0.2
"""Default hurdle height above the course surface [m]."""

COURSES = ("gap", "hurdle")
"""Course names; each has a scene ``scenes/<name>.usda``."""
ROLES = ("before", "after", "hurdle")
"""Box roles, in the order :func:`make_course` and :func:`read_course` list the boxes."""
_ROLE_ID = {"before": ROLE_BEFORE, "after": ROLE_AFTER, "hurdle": ROLE_HURDLE}

ATTR_COURSE = "agile:task"
"""Root attribute holding the course name (``gap`` or ``hurdle``); its name is the scene files'."""
ATTR_GAP_START = "agile:gapStart"
ATTR_GAP_SIZE = "agile:gapSize"
ATTR_HURDLE_HEIGHT = "agile:hurdleHeight"
ATTR_LENGTH = "agile:courseLength"
ATTR_WIDTH = "agile:courseWidth"
ATTR_ROLE = "agile:role"

_TOLERANCE = 1.0e-6


@dataclasses.dataclass(frozen=True)
class CourseBox:
    """One static, axis-aligned box of the course.

    Attributes:
        role: ``"before"``, ``"after"`` or ``"hurdle"``.
        center: Box centre in the course frame [m].
        half_extents: Box half extents along x, y, z [m].
    """

    role: str
    center: tuple[float, float, float]
    half_extents: tuple[float, float, float]

    @classmethod
    def from_bounds(cls, role: str, lower: Sequence[float], upper: Sequence[float]) -> CourseBox:
        """Make a box from its lower and upper corners [m]."""
        lo = np.asarray(lower, dtype=np.float64)
        hi = np.asarray(upper, dtype=np.float64)
        return cls(role, tuple(float(v) for v in 0.5 * (lo + hi)), tuple(float(v) for v in 0.5 * (hi - lo)))

    @property
    def lower(self) -> np.ndarray:
        """Lower corner in the course frame [m]."""
        return np.subtract(self.center, self.half_extents)

    @property
    def upper(self) -> np.ndarray:
        """Upper corner in the course frame [m]."""
        return np.add(self.center, self.half_extents)


@dataclasses.dataclass(frozen=True)
class CourseSpec:
    """A course scene: its boxes and the parameters they follow.

    The boxes follow the gap rule: the ``"before"`` box ends at ``gap_start``, the
    ``"after"`` box begins at ``gap_start + gap_size``, both with their top at z = 0, and
    the ``"hurdle"`` box (hurdle course only) is centred in the gap with its top at
    ``hurdle_height``. Construction checks the rule and raises :class:`ValueError`
    when the boxes do not follow it.

    Attributes:
        course: ``"gap"`` or ``"hurdle"``.
        gap_start: Gap start x [m].
        gap_size: Gap length along x [m].
        hurdle_height: Hurdle top above the course surface [m]; 0 for the gap course.
        boxes: The boxes, in :data:`ROLES` order.
        length: Course length along x [m].
        width: Course width along y [m].
    """

    course: str
    gap_start: float
    gap_size: float
    hurdle_height: float
    boxes: tuple[CourseBox, ...]
    length: float = COURSE_LENGTH
    width: float = COURSE_WIDTH

    def __post_init__(self):
        if self.course not in COURSES:
            raise ValueError(f"course must be one of {COURSES}, got {self.course!r}")
        roles = [box.role for box in self.boxes]
        expected = [r for r in ROLES if r != "hurdle" or self.course == "hurdle"]
        if roles != expected:
            raise ValueError(
                f"a {self.course!r} course needs boxes with roles {expected} in that order, got {roles}"
            )
        check_gap(
            self.gap_start,
            self.gap_size,
            self.hurdle_height if self.has_hurdle else None,
            course_length=self.length,
        )
        if not self.has_hurdle and self.hurdle_height != 0.0:
            raise ValueError(f"hurdle_height of a 'gap' course must be 0, got {self.hurdle_height}")
        for box in self.boxes:
            if min(box.half_extents) <= 0.0:
                raise ValueError(f"box {box.role!r} has non-positive half extents {box.half_extents}")
            laid_out = _layout_box(box, self.gap_start, self.gap_size, self.hurdle_height)
            if not np.allclose(laid_out.center, box.center, atol=_TOLERANCE) or not np.allclose(
                laid_out.half_extents, box.half_extents, atol=_TOLERANCE
            ):
                raise ValueError(
                    f"box {box.role!r} (lower {box.lower}, upper {box.upper}) does not follow the gap rule "
                    f"for gap_start={self.gap_start}, gap_size={self.gap_size}, "
                    f"hurdle_height={self.hurdle_height}"
                )
            if box.role != "hurdle" and abs(box.upper[2]) > _TOLERANCE:
                raise ValueError(f"box {box.role!r} must have its top at z = 0, got {box.upper[2]}")

    @property
    def has_hurdle(self) -> bool:
        """Whether the course has a hurdle box."""
        return self.course == "hurdle"

    def box(self, role: str) -> CourseBox:
        """The box with the given role."""
        for box in self.boxes:
            if box.role == role:
                return box
        raise ValueError(
            f"role {role!r} not in this {self.course!r} course (roles: {[b.role for b in self.boxes]})"
        )

    def with_gap(
        self, gap_start: float, gap_size: float, *, hurdle_height: float | None = None
    ) -> CourseSpec:
        """The same course with its boxes laid out for another gap.

        This is the host-side counterpart of what :meth:`CourseState.apply` does on the
        device.

        Args:
            gap_start: Gap start x [m].
            gap_size: Gap length along x [m].
            hurdle_height: Hurdle top height [m]; ``None`` keeps the current one.
        """
        if hurdle_height is not None and not self.has_hurdle:
            raise ValueError("hurdle_height given, but a 'gap' course has no hurdle")
        h = self.hurdle_height if hurdle_height is None else float(hurdle_height)
        boxes = tuple(_layout_box(box, float(gap_start), float(gap_size), h) for box in self.boxes)
        return dataclasses.replace(
            self, gap_start=float(gap_start), gap_size=float(gap_size), hurdle_height=h, boxes=boxes
        )


def check_gap(
    gap_start: float | np.ndarray,
    gap_size: float | np.ndarray,
    hurdle_height: float | np.ndarray | None = None,
    *,
    course_length: float = COURSE_LENGTH,
) -> None:
    """Check gap parameters, scalars or per-env arrays.

    Args:
        gap_start: Gap start x [m]; at least :data:`MIN_GAP_START`.
        gap_size: Gap length [m]; positive, and the gap must end within the course.
        hurdle_height: Hurdle top height [m], positive; ``None`` skips the check.
        course_length: Course length [m]; the gap must end at or before it.

    Raises:
        ValueError: A value is not finite or out of range; the message names the argument.
    """
    g_x = _checked_finite(gap_start, "gap_start")
    g_s = _checked_finite(gap_size, "gap_size")
    _fail_where(
        g_x < MIN_GAP_START,
        g_x,
        f"gap_start must be at least {MIN_GAP_START} m (the robot starts near x = 0)",
    )
    _fail_where(g_s <= 0.0, g_s, "gap_size must be positive")
    _fail_where(
        g_x + g_s > course_length + _TOLERANCE,
        g_x + g_s,
        f"gap_start + gap_size must not exceed the course length {course_length} m",
    )
    if hurdle_height is not None:
        h = _checked_finite(hurdle_height, "hurdle_height")
        _fail_where(h <= 0.0, h, "hurdle_height must be positive")


def _checked_finite(value, name: str) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    _fail_where(~np.isfinite(a), a, f"{name} must be finite")
    return a


def _fail_where(bad: np.ndarray, values: np.ndarray, message: str) -> None:
    """Raise ``ValueError(message)`` naming the first offending value (and its env) if any is ``bad``."""
    if np.any(bad):
        if np.ndim(bad) == 0:
            raise ValueError(f"{message}, got {float(values)}")
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{message}, got {float(values.flat[i])} at index {i} "
            f"({int(np.count_nonzero(bad))} offending entries)"
        )


def _layout_box(box: CourseBox, gap_start: float, gap_size: float, hurdle_height: float) -> CourseBox:
    """Host mirror of :func:`kernels.course.layout_course` for one box."""
    lo, hi = box.lower, box.upper
    if box.role == "before":
        hi[0] = gap_start
    elif box.role == "after":
        lo[0] = gap_start + gap_size
    else:
        (_, c_y, _), (h_x, h_y, _) = box.center, box.half_extents
        c_z, h_z = 0.5 * (lo[2] + hurdle_height), 0.5 * (hurdle_height - lo[2])
        return CourseBox(box.role, (gap_start + 0.5 * gap_size, c_y, c_z), (h_x, h_y, h_z))
    return CourseBox.from_bounds(box.role, lo, hi)


def make_course(
    course: str = "gap",
    *,
    gap_start: float = GAP_START,
    gap_size: float | None = None,
    hurdle_height: float = HURDLE_HEIGHT,
) -> CourseSpec:
    """Lay out a course from its parameters.

    Ground boxes are :data:`GROUND_THICKNESS` thick and :data:`COURSE_WIDTH` wide, from
    :data:`RUNOUT_START_X` to the gap and from the gap to :data:`RUNOUT_END_X`. The
    hurdle is :data:`HURDLE_THICKNESS` thick and reaches down to :data:`HURDLE_BOTTOM_Z`.

    Args:
        course: ``"gap"`` or ``"hurdle"``.
        gap_start: Gap start x [m].
        gap_size: Gap length [m]; ``None`` takes the course's default (:data:`GAP_SIZE`).
        hurdle_height: Hurdle top height [m]; used by the hurdle course only.
    """
    if course not in COURSES:
        raise ValueError(f"course must be one of {COURSES}, got {course!r}")
    half_w = 0.5 * COURSE_WIDTH
    templates = [
        CourseBox.from_bounds(
            "before", (RUNOUT_START_X, -half_w, -GROUND_THICKNESS), (RUNOUT_END_X, half_w, 0.0)
        ),
        CourseBox.from_bounds(
            "after", (RUNOUT_START_X, -half_w, -GROUND_THICKNESS), (RUNOUT_END_X, half_w, 0.0)
        ),
    ]
    h = 0.0
    if course == "hurdle":
        h = float(hurdle_height)
        t = 0.5 * HURDLE_THICKNESS
        templates.append(CourseBox.from_bounds("hurdle", (-t, -half_w, HURDLE_BOTTOM_Z), (t, half_w, h)))
    g_s = GAP_SIZE[course] if gap_size is None else float(gap_size)
    boxes = tuple(_layout_box(box, float(gap_start), g_s, h) for box in templates)
    return CourseSpec(course=course, gap_start=float(gap_start), gap_size=g_s, hurdle_height=h, boxes=boxes)


def scene_path(course: str) -> Path:
    """Path of the checked-in USD scene of a course (``scenes/<course>.usda``)."""
    if course not in COURSES:
        raise ValueError(f"course must be one of {COURSES}, got {course!r}")
    return Path(str(importlib.resources.files("scenes").joinpath(f"{course}.usda")))


def read_course(path: str | Path) -> CourseSpec:
    """Read a course scene from a USD file.

    The stage must be Z-up in meters. Its default prim carries the ``agile:*`` course
    attributes; every ``UsdGeom.Cube`` below it with an ``agile:role`` attribute is a box.
    Boxes must be axis aligned (translation and scale only).

    Args:
        path: USD file (``.usda``, ``.usdc`` or ``.usd``).

    Raises:
        ValueError: The file is missing, or its content is not a valid course.
    """
    from pxr import Usd, UsdGeom

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"path {str(path)!r} is not a file")
    stage = Usd.Stage.Open(str(path))
    if UsdGeom.GetStageUpAxis(stage) != UsdGeom.Tokens.z:
        raise ValueError(f"{path}: the stage must be Z-up, got {UsdGeom.GetStageUpAxis(stage)!r}")
    if abs(UsdGeom.GetStageMetersPerUnit(stage) - 1.0) > _TOLERANCE:
        raise ValueError(
            f"{path}: the stage must be in meters, got metersPerUnit {UsdGeom.GetStageMetersPerUnit(stage)}"
        )
    root = stage.GetDefaultPrim()
    if not root:
        raise ValueError(f"{path}: the stage has no default prim")

    def root_attr(name):
        attr = root.GetAttribute(name)
        if not attr or not attr.HasAuthoredValue():
            raise ValueError(f"{path}: prim {root.GetPath()} lacks attribute {name!r}")
        return attr.Get()

    xform_cache = UsdGeom.XformCache(Usd.TimeCode.Default())
    boxes = []
    for prim in Usd.PrimRange(root):
        role_attr = prim.GetAttribute(ATTR_ROLE)
        if not prim.IsA(UsdGeom.Cube) or not role_attr or not role_attr.HasAuthoredValue():
            continue
        role = str(role_attr.Get())
        if role not in ROLES:
            raise ValueError(
                f"{path}: prim {prim.GetPath()} has {ATTR_ROLE} {role!r}, expected one of {ROLES}"
            )
        m = np.array(xform_cache.GetLocalToWorldTransform(prim), dtype=np.float64)
        # USD matrices act on row vectors: rows 0-2 are the cube's scaled axes, row 3 its position.
        axes = m[:3, :3]
        scale = np.linalg.norm(axes, axis=1)
        if np.any(scale <= 0.0) or not np.allclose(axes, np.diag(scale), atol=1.0e-9):
            raise ValueError(
                f"{path}: prim {prim.GetPath()} must be axis aligned and unmirrored "
                "(translate and scale only)"
            )
        half = 0.5 * float(UsdGeom.Cube(prim).GetSizeAttr().Get()) * scale
        boxes.append(CourseBox(role, tuple(float(v) for v in m[3, :3]), tuple(float(v) for v in half)))
    boxes.sort(key=lambda b: ROLES.index(b.role))
    return CourseSpec(
        course=str(root_attr(ATTR_COURSE)),
        gap_start=float(root_attr(ATTR_GAP_START)),
        gap_size=float(root_attr(ATTR_GAP_SIZE)),
        hurdle_height=float(root_attr(ATTR_HURDLE_HEIGHT)),
        boxes=tuple(boxes),
        length=float(root_attr(ATTR_LENGTH)),
        width=float(root_attr(ATTR_WIDTH)),
    )


def add_course(
    builder: newton.ModelBuilder, spec: CourseSpec, *, cfg: newton.ModelBuilder.ShapeConfig | None = None
) -> list[int]:
    """Add the course boxes to a builder as static shapes (``body=-1``).

    Call it on the per-world builder before replicating it; the course frame is then
    that world's frame.

    Args:
        builder: Builder to add the boxes to.
        spec: The course.
        cfg: Shape configuration of the boxes; ``None`` uses the builder's default.

    Returns:
        The boxes' shape indices in ``builder``, in ``spec.boxes`` order.
    """
    return [
        builder.add_shape_box(
            body=-1,
            xform=wp.transform(wp.vec3(*box.center), wp.quat_identity()),
            hx=box.half_extents[0],
            hy=box.half_extents[1],
            hz=box.half_extents[2],
            cfg=cfg,
            label=f"course/{box.role}",
        )
        for box in spec.boxes
    ]


class CourseState:
    """Per-world course layout of a replicated model, changed in place on the device.

    The model must come from replicating, once per world, a builder to which
    :func:`add_course` added ``spec``. Shapes of world ``w`` are numbered from
    ``model.shape_world_start[w]`` in the order they were added to the per-world
    builder, so the global index of a course box is
    ``model.shape_world_start[w] + shape_ids[k]``; :attr:`shape_ids` holds them.
    Worlds may be placed apart (``replicate`` spacing or transforms): each world's course
    frame is taken from where its boxes were built, and gap parameters are in that frame.

    :meth:`apply` writes ``model.shape_transform``, ``model.shape_scale`` and the
    derived ``model.shape_collision_radius`` and local collision AABBs of the changed
    worlds; nothing is rebuilt. Newton's :class:`~newton.CollisionPipeline` reads these
    every step. Solvers that cache geometry must be told with
    ``solver.notify_model_changed(newton.ModelFlags.SHAPE_PROPERTIES)`` before the next
    step (:meth:`apply_and_notify` does both), and a model shape BVH used for ray casts
    (:func:`newton.intersect_ray`) must be refit with ``model.bvh_refit_shapes(state)``.

    Args:
        model: Finalized model, one world per env.
        spec: The course added to each world.
        shape_ids: Shape indices returned by :func:`add_course` on the per-world builder.

    Raises:
        ValueError: The model's course shapes do not match ``spec`` and ``shape_ids``.
    """

    def __init__(self, model: newton.Model, spec: CourseSpec, shape_ids: Sequence[int]):
        local = np.asarray(shape_ids, dtype=np.int64)
        if local.shape != (len(spec.boxes),):
            raise ValueError(
                f"shape_ids must hold {len(spec.boxes)} indices (one per box), got {list(shape_ids)}"
            )
        num_envs = model.world_count
        if num_envs < 1:
            raise ValueError("model must have at least one world")
        starts = model.shape_world_start.numpy()
        ids = starts[:num_envs, None] + local[None, :]
        counts = starts[1 : num_envs + 1] - starts[:num_envs]
        if np.any(local < 0) or np.any(local[None, :] >= counts[:, None]):
            raise ValueError(
                f"shape_ids {list(shape_ids)} out of range of the per-world shape counts {counts}"
            )
        half = np.array([box.half_extents for box in spec.boxes])
        if (
            np.any(model.shape_world.numpy()[ids] != np.arange(num_envs)[:, None])
            or np.any(model.shape_body.numpy()[ids] != -1)
            or np.any(model.shape_type.numpy()[ids] != int(newton.GeoType.BOX))
            or not np.allclose(model.shape_scale.numpy()[ids], half[None], atol=1.0e-5)
        ):
            raise ValueError("shape_ids do not name static boxes of spec's size in every world of model")

        device = model.device
        self.model = model
        """The model whose shapes this state moves."""
        self.spec = spec
        """The course as built."""
        self.num_envs = num_envs
        """Number of worlds (envs)."""
        self.roles = tuple(box.role for box in spec.boxes)
        """Role of each column of :attr:`shape_ids`."""
        self.shape_ids = wp.array(ids, dtype=wp.int32, device=device)
        """Global shape index of each world's course boxes, shape [num_envs, box_count]."""
        self.gap_start = wp.full(num_envs, spec.gap_start, dtype=wp.float32, device=device)
        """Per-world gap start x in the course frame [m], shape [num_envs]."""
        self.gap_size = wp.full(num_envs, spec.gap_size, dtype=wp.float32, device=device)
        """Per-world gap size [m], shape [num_envs]."""
        self.hurdle_height = wp.full(num_envs, spec.hurdle_height, dtype=wp.float32, device=device)
        """Per-world hurdle height [m], 0 without a hurdle, shape [num_envs]."""

        self._box_role = wp.array([_ROLE_ID[r] for r in self.roles], dtype=wp.int32, device=device)
        self._box_center = wp.array([box.center for box in spec.boxes], dtype=wp.vec3, device=device)
        self._box_half = wp.array([box.half_extents for box in spec.boxes], dtype=wp.vec3, device=device)
        self._all_worlds = wp.full(num_envs, True, dtype=wp.bool, device=device)
        self._world_frame = wp.empty(num_envs, dtype=wp.transform, device=device)
        wp.launch(
            course_world_frames,
            dim=num_envs,
            inputs=[model.shape_transform, self.shape_ids, self._box_center],
            outputs=[self._world_frame],
            device=device,
        )

    def apply(
        self,
        gap_start: float | np.ndarray | wp.array,
        gap_size: float | np.ndarray | wp.array,
        *,
        hurdle_height: float | np.ndarray | wp.array | None = None,
        env_mask: np.ndarray | wp.array | None = None,
        validate: bool = True,
    ) -> None:
        """Lay out the course of the masked worlds for new gap parameters.

        Values are scalars (the same for every world) or per-world arrays of shape
        [num_envs]: NumPy arrays or Warp ``float32`` arrays on the model's device
        (torch tensors via :func:`warp.from_torch`). Entries of unmasked worlds are
        ignored. One kernel launch; with Warp inputs and ``validate=False`` there is no
        host transfer.

        Args:
            gap_start: Gap start x in the course frame [m].
            gap_size: Gap length along x [m].
            hurdle_height: Hurdle top height [m]; ``None`` keeps each world's current one.
                Only for the hurdle course.
            env_mask: Which worlds change, boolean, shape [num_envs]; ``None`` changes all.
            validate: Check the masked values with :func:`check_gap` (copies Warp inputs
                to the host).

        Raises:
            ValueError: A value or the mask is malformed or out of range.
        """
        if hurdle_height is not None and not self.spec.has_hurdle:
            raise ValueError("hurdle_height given, but a 'gap' course has no hurdle")
        mask = self._all_worlds if env_mask is None else self._per_world(env_mask, "env_mask", wp.bool)
        g_x = self._per_world(gap_start, "gap_start", wp.float32)
        g_s = self._per_world(gap_size, "gap_size", wp.float32)
        h = (
            self.hurdle_height
            if hurdle_height is None
            else self._per_world(hurdle_height, "hurdle_height", wp.float32)
        )
        if validate:
            # Unmasked entries are ignored: check them as the (valid) built values.
            m = mask.numpy()
            spec = self.spec
            check_gap(
                np.where(m, g_x.numpy(), spec.gap_start),
                np.where(m, g_s.numpy(), spec.gap_size),
                np.where(m, h.numpy(), spec.hurdle_height) if spec.has_hurdle else None,
                course_length=spec.length,
            )
        model = self.model
        wp.launch(
            layout_course,
            dim=(self.num_envs, len(self.roles)),
            inputs=[
                mask,
                g_x,
                g_s,
                h,
                self.shape_ids,
                self._box_role,
                self._box_center,
                self._box_half,
                self._world_frame,
            ],
            outputs=[
                self.gap_start,
                self.gap_size,
                self.hurdle_height,
                model.shape_transform,
                model.shape_scale,
                model.shape_collision_radius,
                model.shape_collision_aabb_lower,
                model.shape_collision_aabb_upper,
            ],
            device=model.device,
        )

    def apply_and_notify(
        self,
        solver: newton.solvers.SolverBase,
        gap_start: float | np.ndarray | wp.array,
        gap_size: float | np.ndarray | wp.array,
        **kwargs,
    ) -> None:
        """:meth:`apply`, then ``solver.notify_model_changed(newton.ModelFlags.SHAPE_PROPERTIES)``.

        Args:
            solver: Solver stepping :attr:`model`.
            gap_start: Gap start x in the course frame [m].
            gap_size: Gap length along x [m].
            **kwargs: Keyword options of :meth:`apply`.
        """
        self.apply(gap_start, gap_size, **kwargs)
        solver.notify_model_changed(newton.ModelFlags.SHAPE_PROPERTIES)

    def _per_world(self, value, name: str, dtype) -> wp.array:
        """A per-world Warp array on the model's device from a scalar or an array."""
        n = self.num_envs
        device = self.model.device
        if isinstance(value, wp.array):
            if value.shape != (n,) or value.dtype != dtype:
                raise ValueError(
                    f"{name} must have shape ({n},) and dtype {dtype.__name__}, "
                    f"got {value.shape} {value.dtype.__name__}"
                )
            if value.device != device:
                raise ValueError(f"{name} must be on device {device}, got {value.device}")
            return value
        a = np.asarray(value)
        if a.ndim == 0 and dtype is not wp.bool:
            return wp.full(n, float(a), dtype=dtype, device=device)
        if a.shape != (n,):
            raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
        if dtype is wp.bool:
            if a.dtype != np.bool_:
                raise ValueError(f"{name} must be boolean, got dtype {a.dtype}")
            return wp.array(a, dtype=wp.bool, device=device)
        return wp.array(a.astype(np.float32), dtype=dtype, device=device)
