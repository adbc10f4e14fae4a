"""The checked-in course scenes: content, reading, building and regeneration."""

import newton
import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom

from agile_newton import course
from agile_newton.course import CourseSpec, add_course, make_course, read_course, scene_path
from scenes import make_scenes

EXPECTED = {
    "gap": {"agile:gapStart": 2.0, "agile:gapSize": 0.9, "agile:hurdleHeight": 0.0},
    "hurdle": {"agile:gapStart": 2.0, "agile:gapSize": 0.45, "agile:hurdleHeight": 0.2},
}


@pytest.mark.parametrize("task", course.COURSES)
def test_scene_prims_and_attributes(task):
    stage = Usd.Stage.Open(str(scene_path(task)))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    root = stage.GetDefaultPrim()
    assert root.GetPath() == "/Course"
    assert root.GetAttribute("agile:task").Get() == task
    for name, value in EXPECTED[task].items():
        assert root.GetAttribute(name).Get() == pytest.approx(value)
    assert root.GetAttribute("agile:courseLength").Get() == 6.0
    assert root.GetAttribute("agile:courseWidth").Get() == 2.0
    roles = {"Before": "before", "After": "after"} | ({"Hurdle": "hurdle"} if task == "hurdle" else {})
    cubes = [p for p in root.GetChildren() if p.IsA(UsdGeom.Cube)]
    assert {p.GetName(): p.GetAttribute("agile:role").Get() for p in cubes} == roles


@pytest.mark.parametrize("task", course.COURSES)
def test_read_course_geometry(task):
    spec = read_course(scene_path(task))
    assert spec == make_course(task)
    g_x, g_s = EXPECTED[task]["agile:gapStart"], EXPECTED[task]["agile:gapSize"]
    before, after = spec.box("before"), spec.box("after")
    np.testing.assert_allclose(before.lower, [-1.0, -1.0, -0.5])
    np.testing.assert_allclose(before.upper, [g_x, 1.0, 0.0])
    np.testing.assert_allclose(after.lower, [g_x + g_s, -1.0, -0.5])
    np.testing.assert_allclose(after.upper, [8.0, 1.0, 0.0])
    gap_xs = np.linspace(g_x + 1e-3, g_x + g_s - 1e-3, 50)
    if task == "hurdle":
        hurdle = spec.box("hurdle")
        np.testing.assert_allclose(hurdle.center[0], g_x + 0.5 * g_s)
        np.testing.assert_allclose(hurdle.upper[2], 0.2)
        assert hurdle.lower[2] <= -1.0
        assert 0.05 <= 2.0 * hurdle.half_extents[0] <= 0.1
        gap_xs = gap_xs[np.abs(gap_xs - hurdle.center[0]) > hurdle.half_extents[0]]
    else:
        with pytest.raises(ValueError, match="role 'hurdle'"):
            spec.box("hurdle")
    # Nothing at all under the gap, outside the hurdle.
    for box in spec.boxes:
        assert not np.any((gap_xs > box.lower[0]) & (gap_xs < box.upper[0])), box.role


@pytest.mark.parametrize("task", course.COURSES)
def test_world_from_scene(task, device):
    spec = read_course(scene_path(task))
    world = newton.ModelBuilder()
    ids = add_course(world, spec)
    scene = newton.ModelBuilder()
    scene.replicate(world, 2)
    model = scene.finalize(device=device)
    assert model.shape_count == 2 * len(spec.boxes)
    xform = model.shape_transform.numpy()
    scale = model.shape_scale.numpy()
    for w in range(2):
        for local, box in zip(ids, spec.boxes, strict=True):
            s = w * len(spec.boxes) + local
            assert model.shape_label[s].endswith(f"course/{box.role}")
            np.testing.assert_allclose(xform[s, :3], box.center, atol=1e-6)
            np.testing.assert_allclose(xform[s, 3:], [0.0, 0.0, 0.0, 1.0])
            np.testing.assert_allclose(scale[s], box.half_extents, atol=1e-6)
    assert np.all(model.shape_body.numpy() == -1)
    assert np.all(model.shape_type.numpy() == int(newton.GeoType.BOX))


def test_make_scenes_reproduces_checked_in_files(tmp_path):
    make_scenes.main(["--out-dir", str(tmp_path)])
    for task in course.COURSES:
        assert read_course(tmp_path / f"{task}.usda") == read_course(scene_path(task))


def _write_modified(tmp_path, edit):
    path = tmp_path / "course.usda"
    make_scenes.write_scene(make_course("hurdle"), path)
    stage = Usd.Stage.Open(str(path))
    edit(stage)
    stage.GetRootLayer().Save()
    return path


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda st: st.GetPrimAtPath("/Course").RemoveProperty("agile:gapSize"), "agile:gapSize"),
        (lambda st: st.GetPrimAtPath("/Course").GetAttribute("agile:gapStart").Set(2.5), "gap rule"),
        (lambda st: st.GetPrimAtPath("/Course/Hurdle").GetAttribute("agile:role").Set("wall"), "agile:role"),
        (lambda st: st.RemovePrim("/Course/Hurdle"), "roles"),
        (
            lambda st: UsdGeom.Xformable(st.GetPrimAtPath("/Course/After")).AddRotateZOp().Set(10.0),
            "axis aligned",
        ),
        (lambda st: UsdGeom.SetStageUpAxis(st, UsdGeom.Tokens.y), "Z-up"),
        (
            lambda st: UsdGeom.Xformable(st.GetPrimAtPath("/Course/Before"))
            .GetOrderedXformOps()[0]
            .Set(Gf.Vec3d(0.5, 0.0, -0.2)),
            "top at z = 0",
        ),
    ],
)
def test_read_course_rejects_malformed_scenes(tmp_path, edit, match):
    path = _write_modified(tmp_path, edit)
    with pytest.raises(ValueError, match=match):
        read_course(path)


def test_read_course_rejects_missing_file(tmp_path):
    with pytest.raises(ValueError, match="not a file"):
        read_course(tmp_path / "missing.usda")


def test_spec_checks_its_boxes():
    spec = make_course("gap")
    with pytest.raises(ValueError, match="roles"):
        CourseSpec("gap", 2.0, 0.9, 0.0, spec.boxes[::-1])
    with pytest.raises(ValueError, match="hurdle_height"):
        CourseSpec("gap", 2.0, 0.9, 0.2, spec.boxes)
    moved = spec.with_gap(2.5, 0.6)
    assert moved.box("before").upper[0] == pytest.approx(2.5)
    assert moved.box("after").lower[0] == pytest.approx(3.1)
