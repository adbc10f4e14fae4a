"""Write the course scenes ``gap.usda`` and ``hurdle.usda``.

Run ``python -m scenes.make_scenes`` (optionally ``--out-dir DIR``). Each scene is a
Z-up, meter-unit stage whose default prim ``/Course`` carries the course attributes
(``agile:task``, ``agile:gapStart``, ``agile:gapSize``, ``agile:hurdleHeight``,
``agile:courseLength``, ``agile:courseWidth``) and holds one ``UsdGeom.Cube`` per box
(size 2, so its scale is the box half extents) with an ``agile:role`` attribute and the
``PhysicsCollisionAPI``. :func:`agile_newton.course.read_course` reads them back.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics

from agile_newton.course import (
    ATTR_COURSE,
    ATTR_GAP_SIZE,
    ATTR_GAP_START,
    ATTR_HURDLE_HEIGHT,
    ATTR_LENGTH,
    ATTR_ROLE,
    ATTR_WIDTH,
    COURSES,
    CourseSpec,
    make_course,
)

_COLORS = {"before": (0.45, 0.45, 0.45), "after": (0.45, 0.45, 0.45), "hurdle": (0.8, 0.35, 0.1)}


def write_scene(spec: CourseSpec, path: str | Path) -> None:
    """Write a course as a USD scene.

    Args:
        spec: The course.
        path: Output file; ``.usda`` writes text.
    """
    layer = Sdf.Layer.CreateAnonymous(".usda")
    stage = Usd.Stage.Open(layer)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    layer.documentation = (
        f"Agile locomotion course, task {spec.course!r}: gap of {spec.gap_size} m at x = {spec.gap_start} m"
        + (f", {spec.hurdle_height} m hurdle at its centre" if spec.has_hurdle else "")
        + ". Written by python -m scenes.make_scenes."
    )

    root = UsdGeom.Xform.Define(stage, "/Course").GetPrim()
    stage.SetDefaultPrim(root)
    root.CreateAttribute(ATTR_COURSE, Sdf.ValueTypeNames.Token, custom=True).Set(spec.course)
    root.CreateAttribute(ATTR_GAP_START, Sdf.ValueTypeNames.Double, custom=True).Set(spec.gap_start)
    root.CreateAttribute(ATTR_GAP_SIZE, Sdf.ValueTypeNames.Double, custom=True).Set(spec.gap_size)
    root.CreateAttribute(ATTR_HURDLE_HEIGHT, Sdf.ValueTypeNames.Double, custom=True).Set(spec.hurdle_height)
    root.CreateAttribute(ATTR_LENGTH, Sdf.ValueTypeNames.Double, custom=True).Set(spec.length)
    root.CreateAttribute(ATTR_WIDTH, Sdf.ValueTypeNames.Double, custom=True).Set(spec.width)

    for box in spec.boxes:
        cube = UsdGeom.Cube.Define(stage, f"/Course/{box.role.capitalize()}")
        cube.CreateSizeAttr(2.0)
        cube.CreateExtentAttr([Gf.Vec3f(-1.0), Gf.Vec3f(1.0)])
        cube.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*box.center))
        cube.AddScaleOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*box.half_extents))
        cube.CreateDisplayColorAttr([Gf.Vec3f(*_COLORS[box.role])])
        cube.GetPrim().CreateAttribute(ATTR_ROLE, Sdf.ValueTypeNames.Token, custom=True).Set(box.role)
        UsdPhysics.CollisionAPI.Apply(cube.GetPrim())

    if not layer.Export(str(path)):
        raise OSError(f"could not write {path}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out-dir", type=Path, default=Path(__file__).parent, help="directory to write <course>.usda into"
    )
    args = parser.parse_args(argv)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    for course in COURSES:
        path = args.out_dir / f"{course}.usda"
        write_scene(make_course(course), path)
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
