"""Run one episode of a trained policy and write it as a time-sampled USD stage.

Example::

    python -m train.export_usd --checkpoint runs/gap --gap-start 2.75 --out jump.usda
    python -m train.export_usd --checkpoint runs/hurdle/stage_3/best.pt --out hurdle.usdc

The stage (Z-up, meters) plays at the policy rate: one time code per policy step, 100 time
codes and frames per second, from time code 0 to the episode's last step. It holds:

* ``/Episode/A1/<body>``: one Xform per robot body with time-sampled ``xformOp:translate`` and
  ``xformOp:orient``, holding the body's collision primitives (cubes, cylinders, spheres) as
  static child prims;
* ``/Episode/Course``: the course boxes as in ``scenes/<course>.usda`` (same ``agile:*``
  attributes), laid out for the episode's gap;
* ``/Episode/MentorTarget``: a small sphere at the mentor target, visible until reached
  (only when the task has a mentor).

The layer's ``customLayerData`` records the checkpoint file, stage, mentor and outcome.
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import newton
import numpy as np
import tyro
from pxr import Gf, Sdf, Tf, Usd, UsdGeom, Vt

from agile_newton.course import GAP_SIZE, GAP_START
from agile_newton.episode_record import EpisodeRecord
from scenes.make_scenes import write_scene
from train import checkpoint
from train.errors import INPUT_ERRORS, exit_on_error
from train.evaluation_task import EpisodeOptions, evaluation_task
from train.record import record_episode
from train.stage_result import PolicyCheckpoint, load_checkpoint

if TYPE_CHECKING:
    from agile_newton.env import MentorEnv

USD_SUFFIXES = (".usda", ".usdc", ".usd")
TARGET_MARKER_RADIUS = 0.03
"""Radius of the mentor-target marker sphere [m] (the target's capture radius is the mentor's M5)."""
_BODY_COLORS = {
    "trunk": (0.2, 0.2, 0.22),
    "hip": (0.55, 0.55, 0.6),
    "upper": (0.75, 0.75, 0.8),
    "lower": (0.35, 0.35, 0.4),
}
_TARGET_COLOR = (0.1, 0.8, 0.2)


@dataclasses.dataclass(kw_only=True)
class ExportArgs(EpisodeOptions):
    """Options of an episode export."""

    out: Path = Path("episode.usda")
    """Output USD file; .usda writes text, .usdc (or .usd) binary crate."""
    gap_start: float = GAP_START
    """Gap start g_x [m]."""
    gap_size: float | None = None
    """Gap size g_s [m]; default: the course's (0.9 m gap, 0.45 m hurdle)."""


def _name(label: str) -> str:
    return Tf.MakeValidIdentifier(label.rsplit("/", 1)[-1])


def _pose_ops(xformable):
    """Add a translate and an orient op (float precision) to a prim."""
    return (
        xformable.AddTranslateOp(UsdGeom.XformOp.PrecisionFloat),
        xformable.AddOrientOp(UsdGeom.XformOp.PrecisionFloat),
    )


def _set_pose(ops, pose: np.ndarray, time=None) -> None:
    """Set a pose (position, quaternion xyzw) on ``(translate, orient)`` ops (``time=None``: the default)."""
    t = Usd.TimeCode.Default() if time is None else Usd.TimeCode(time)
    px, py, pz, x, y, z, w = (float(v) for v in pose)
    ops[0].Set(Gf.Vec3f(px, py, pz), t)
    ops[1].Set(Gf.Quatf(w, x, y, z), t)


def _add_shape(stage, path: str, shape_type: int, scale: np.ndarray, transform: np.ndarray, color) -> None:
    """Add one collision primitive of a body as a static child prim."""
    if shape_type == int(newton.GeoType.BOX):
        prim = UsdGeom.Cube.Define(stage, path)
        prim.CreateSizeAttr(2.0)
        prim.CreateExtentAttr([Gf.Vec3f(-1.0), Gf.Vec3f(1.0)])
    elif shape_type == int(newton.GeoType.SPHERE):
        prim = UsdGeom.Sphere.Define(stage, path)
        r = float(scale[0])
        prim.CreateRadiusAttr(r)
        prim.CreateExtentAttr([Gf.Vec3f(-r), Gf.Vec3f(r)])
    elif shape_type == int(newton.GeoType.CYLINDER):
        prim = UsdGeom.Cylinder.Define(stage, path)
        r, h = float(scale[0]), float(scale[1])
        prim.CreateRadiusAttr(r)
        prim.CreateHeightAttr(2.0 * h)
        prim.CreateAxisAttr(UsdGeom.Tokens.z)
        prim.CreateExtentAttr([Gf.Vec3f(-r, -r, -h), Gf.Vec3f(r, r, h)])
    else:
        raise ValueError(f"{path}: unsupported collision shape type {newton.GeoType(shape_type).name}")
    _set_pose(_pose_ops(prim), transform)
    if shape_type == int(newton.GeoType.BOX):
        prim.AddScaleOp(UsdGeom.XformOp.PrecisionFloat).Set(Gf.Vec3f(*(float(v) for v in scale)))
    prim.CreateDisplayColorAttr([Gf.Vec3f(*color)])


def _copy_course(stage, record: EpisodeRecord, spec, path: str) -> None:
    """Write the episode's course as ``scenes.make_scenes`` does and copy it to ``path``."""
    laid_out = spec.with_gap(
        record.gap_start, record.gap_size, hurdle_height=record.hurdle_height if spec.has_hurdle else None
    )
    with tempfile.TemporaryDirectory() as tmp:
        scene = Path(tmp) / "course.usda"
        write_scene(laid_out, scene)
        source = Sdf.Layer.FindOrOpen(str(scene))
        if not Sdf.CopySpec(source, f"/{source.defaultPrim}", stage.GetRootLayer(), path):
            raise OSError(f"could not copy the course into {path}")


def write_episode_usd(
    record: EpisodeRecord, env: MentorEnv, path: str | Path, *, policy: PolicyCheckpoint | None = None
) -> None:
    """Write a recorded episode as a time-sampled USD stage (layout in the module docstring).

    Args:
        record: The episode (from a one-env world).
        env: The env it ran in: its model gives the bodies and their collision shapes, its
            course spec the boxes.
        path: Output file, ``.usda``, ``.usdc`` or ``.usd``.
        policy: The checkpoint that acted, noted in the layer's custom data.

    Raises:
        ValueError: Unsupported file suffix or collision shape type.
        OSError: The file cannot be written.
    """
    path = Path(path)
    if path.suffix not in USD_SUFFIXES:
        raise ValueError(f"output must end in one of {USD_SUFFIXES}, got {path.name!r}")
    model = env.sim.model
    bodies = env.sim.bodies_per_env
    frames = record.length
    rate = 1.0 / record.dt

    layer = Sdf.Layer.CreateAnonymous(".usda")
    stage = Usd.Stage.Open(layer)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(rate)
    stage.SetFramesPerSecond(rate)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(frames - 1)
    layer.documentation = (
        f"A1 episode on the {record.course} course (gap {record.gap_size:g} m at {record.gap_start:g} m), "
        f"{frames} policy steps at {rate:g} Hz, outcome {record.outcome}. "
        "Written by python -m train.export_usd."
    )
    data = {"outcome": record.outcome, "episode_return": record.episode_return, "policy_rate_hz": rate}
    if policy is not None:
        data |= {
            "checkpoint": str(policy.path),
            "algo": policy.algo,
            "stage": policy.stage,
            "mentor": Vt.FloatArray([float(v) for v in policy.mentor]),
        }
    layer.customLayerData = data

    root = UsdGeom.Xform.Define(stage, "/Episode")
    stage.SetDefaultPrim(root.GetPrim())
    _copy_course(stage, record, env.spec, "/Episode/Course")

    UsdGeom.Xform.Define(stage, "/Episode/A1")
    labels = list(model.body_label[:bodies])
    shape_body = model.shape_body.numpy()
    shape_type = model.shape_type.numpy()
    shape_scale = model.shape_scale.numpy()
    shape_transform = model.shape_transform.numpy()
    for b, label in enumerate(labels):
        name = _name(label)
        body = UsdGeom.Xform.Define(stage, f"/Episode/A1/{name}")
        ops = _pose_ops(body)
        for k in range(frames):
            _set_pose(ops, record.body_q[k, b], time=k)
        color = next((c for part, c in _BODY_COLORS.items() if name.endswith(part)), _BODY_COLORS["trunk"])
        for j, s in enumerate(np.flatnonzero(shape_body == b)):
            _add_shape(
                stage,
                f"{body.GetPath()}/collision_{j}",
                int(shape_type[s]),
                shape_scale[s],
                shape_transform[s],
                color,
            )

    if record.use_mentor:
        marker = UsdGeom.Sphere.Define(stage, "/Episode/MentorTarget")
        marker.CreateRadiusAttr(TARGET_MARKER_RADIUS)
        marker.CreateExtentAttr([Gf.Vec3f(-TARGET_MARKER_RADIUS), Gf.Vec3f(TARGET_MARKER_RADIUS)])
        position = Gf.Vec3f(*(float(v) for v in record.mentor_target))
        marker.AddTranslateOp(UsdGeom.XformOp.PrecisionFloat).Set(position)
        marker.CreateDisplayColorAttr([Gf.Vec3f(*_TARGET_COLOR)])
        visibility = marker.CreateVisibilityAttr()
        changes = np.flatnonzero(np.diff(record.collected.astype(np.int8), prepend=-1))
        for k in changes:
            token = UsdGeom.Tokens.invisible if record.collected[k] else UsdGeom.Tokens.inherited
            visibility.Set(token, int(k))

    path.parent.mkdir(parents=True, exist_ok=True)
    if not layer.Export(str(path)):
        raise OSError(f"could not write {path}")


def export(args: ExportArgs) -> tuple[EpisodeRecord, Path]:
    """Run the episode ``args`` describe and write it; returns the record and the output path.

    Raises:
        ValueError: Bad options (gap outside the course, unsupported file suffix).
        CheckpointError: Missing or unreadable checkpoint.
    """
    if args.out.suffix not in USD_SUFFIXES:
        raise ValueError(f"--out must end in one of {USD_SUFFIXES}, got {args.out.name!r}")
    policy = load_checkpoint(args.checkpoint, stage=args.stage, member=args.member)
    course = args.course or policy.course
    gap_size = GAP_SIZE[course] if args.gap_size is None else args.gap_size
    task = evaluation_task(
        args.stage or policy.stage,
        course,
        gap_start=args.gap_start,
        gap_size=gap_size,
        episode_seconds=args.episode_seconds,
    )
    checkpoint.check_writable(args.out.parent, what="--out directory")  # before the episode runs
    record, env = record_episode(policy, task, device=args.device, seed=args.seed, desc="episode")
    write_episode_usd(record, env, args.out, policy=policy)
    return record, args.out


def main(argv: list[str] | None = None) -> None:
    """Command line: record one episode of a stage result and write it as a USD stage."""
    import warp as wp

    args = tyro.cli(ExportArgs, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.log_level = wp.LOG_WARNING
    with exit_on_error(catch=INPUT_ERRORS):
        record, out = export(args)
    seconds = record.length * record.dt
    print(
        f"wrote {out}: {record.length} frames at {1.0 / record.dt:g} Hz ({seconds:.2f} s), "
        f"outcome {record.outcome}, return {record.episode_return:.3f}, {out.stat().st_size / 1e6:.2f} MB"
    )


if __name__ == "__main__":
    main()
