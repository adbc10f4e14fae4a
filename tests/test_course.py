"""Per-world course layout: shape indexing, in-place moves, masking, validation, solver view."""

import newton
import numpy as np
import pytest
import warp as wp

from agile_newton.course import CourseState, add_course, make_course


def build(task, num_envs, device, *, body_x=1.5, spacing=(0.0, 0.0, 0.0), ground_plane=False):
    """A free 0.2 m box body (added before the course, so course ids do not start at 0) per world."""
    spec = make_course(task)
    world = newton.ModelBuilder()
    body = world.add_body(xform=wp.transform(wp.vec3(body_x, 0.0, 0.15), wp.quat_identity()))
    world.add_shape_box(body, hx=0.1, hy=0.1, hz=0.1)
    ids = add_course(world, spec)
    scene = newton.ModelBuilder()
    if ground_plane:
        scene.add_ground_plane(height=-5.0)
    scene.replicate(world, num_envs, spacing=spacing)
    model = scene.finalize(device=device)
    return spec, ids, model, CourseState(model, spec, ids)


def world_boxes(model, state):
    """(centre, half extents) of every world's course boxes, shape [num_envs, box_count, 3] each."""
    ids = state.shape_ids.numpy()
    return model.shape_transform.numpy()[ids][..., :3], model.shape_scale.numpy()[ids]


def test_shape_ids_map_to_world_shapes(device):
    spec, ids, model, state = build("hurdle", 3, device, spacing=(0.0, 4.0, 0.0), ground_plane=True)
    assert ids == [1, 2, 3]
    start = model.shape_world_start.numpy()
    assert start[0] == 1  # the global ground plane comes first
    expected = start[:3, None] + np.asarray(ids)[None, :]
    np.testing.assert_array_equal(state.shape_ids.numpy(), expected)
    np.testing.assert_array_equal(
        model.shape_world.numpy()[expected], np.repeat(np.arange(3)[:, None], 3, axis=1)
    )
    for w in range(3):
        for k, role in enumerate(state.roles):
            assert model.shape_label[expected[w, k]].endswith(f"course/{role}")


def test_apply_moves_only_masked_worlds_in_place(device):
    spec, _, model, state = build("hurdle", 3, device, spacing=(0.0, 4.0, 0.0))
    arrays = [model.shape_transform, model.shape_scale, model.shape_collision_radius]
    ptrs = [a.ptr for a in arrays]
    shape_count = model.shape_count
    centre0, half0 = world_boxes(model, state)
    offset = centre0[:, 0] - np.asarray(spec.boxes[0].center)  # world origins from the spacing

    g_x, g_s, h = [2.5, 1.0, 3.0], [0.6, 2.0, 0.3], [0.25, 1.0, 0.15]
    state.apply(g_x, g_s, hurdle_height=np.array(h), env_mask=np.array([True, False, True]))

    assert model.shape_count == shape_count
    after = [model.shape_transform, model.shape_scale, model.shape_collision_radius]
    assert all(a is b for a, b in zip(arrays, after, strict=True)) and [a.ptr for a in after] == ptrs
    centre, half = world_boxes(model, state)
    for w in (0, 2):
        moved = spec.with_gap(g_x[w], g_s[w], hurdle_height=h[w])
        np.testing.assert_allclose(
            centre[w], np.array([b.center for b in moved.boxes]) + offset[w], atol=1e-5
        )
        np.testing.assert_allclose(half[w], [b.half_extents for b in moved.boxes], atol=1e-5)
    np.testing.assert_array_equal(centre[1], centre0[1])
    np.testing.assert_array_equal(half[1], half0[1])
    assert not np.allclose(centre[0], centre[2] - offset[2] + offset[0])
    np.testing.assert_allclose(state.gap_start.numpy(), [2.5, spec.gap_start, 3.0])
    np.testing.assert_allclose(state.gap_size.numpy(), [0.6, spec.gap_size, 0.3])
    np.testing.assert_allclose(state.hurdle_height.numpy(), [0.25, spec.hurdle_height, 0.15])
    radius = model.shape_collision_radius.numpy()[state.shape_ids.numpy()]
    np.testing.assert_allclose(radius, np.linalg.norm(half, axis=-1), rtol=1e-6)

    # Scalars apply to every world; the hurdle height is kept when not given.
    state.apply(2.0, 0.45)
    centre, half = world_boxes(model, state)
    for w, kept_h in enumerate([0.25, 0.2, 0.15]):
        moved = spec.with_gap(2.0, 0.45, hurdle_height=kept_h)
        np.testing.assert_allclose(
            centre[w], np.array([b.center for b in moved.boxes]) + offset[w], atol=1e-5
        )
        np.testing.assert_allclose(half[w], [b.half_extents for b in moved.boxes], atol=1e-5)


def test_apply_takes_device_arrays(device):
    spec, _, model, state = build("gap", 2, device)
    g_x = wp.array([2.2, 3.0], dtype=wp.float32, device=device)
    g_s = wp.array([0.5, 0.9], dtype=wp.float32, device=device)
    mask = wp.array([False, True], dtype=wp.bool, device=device)
    state.apply(g_x, g_s, env_mask=mask, validate=False)
    centre, half = world_boxes(model, state)
    moved = spec.with_gap(3.0, 0.9)
    np.testing.assert_allclose(centre[1], [b.center for b in moved.boxes], atol=1e-5)
    np.testing.assert_allclose(half[1], [b.half_extents for b in moved.boxes], atol=1e-5)
    np.testing.assert_allclose(centre[0], [b.center for b in spec.boxes], atol=1e-6)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"gap_start": 2.0, "gap_size": 0.0}, "gap_size must be positive"),
        ({"gap_start": 2.0, "gap_size": [0.9, -0.1]}, "gap_size must be positive, got -0.1.* index 1"),
        ({"gap_start": float("nan"), "gap_size": 0.9}, "gap_start must be finite"),
        ({"gap_start": 2.0, "gap_size": [0.9, float("inf")]}, "gap_size must be finite"),
        ({"gap_start": 0.2, "gap_size": 0.9}, "gap_start must be at least"),
        ({"gap_start": 5.5, "gap_size": 0.9}, "course length"),
        ({"gap_start": 2.0, "gap_size": 0.9, "hurdle_height": 0.0}, "hurdle_height must be positive"),
        ({"gap_start": [2.0, 2.0, 2.0], "gap_size": 0.9}, r"gap_start must have shape \(2,\)"),
        ({"gap_start": 2.0, "gap_size": 0.9, "env_mask": np.array([1, 0])}, "env_mask must be boolean"),
        (
            {"gap_start": 2.0, "gap_size": wp.array([0.9, 0.9], dtype=wp.float64, device="cpu")},
            "gap_size must have shape",
        ),
    ],
)
def test_apply_rejects_bad_input(kwargs, match):
    _, _, model, state = build("hurdle", 2, "cpu")
    before = model.shape_transform.numpy().copy()
    with pytest.raises(ValueError, match=match):
        state.apply(**kwargs)
    np.testing.assert_array_equal(model.shape_transform.numpy(), before)


def test_apply_ignores_unmasked_values_and_checks_course():
    _, _, _, state = build("gap", 2, "cpu")
    state.apply([float("nan"), 2.5], [0.9, 0.9], env_mask=np.array([False, True]))
    np.testing.assert_allclose(state.gap_start.numpy(), [2.0, 2.5])
    with pytest.raises(ValueError, match="no hurdle"):
        state.apply(2.0, 0.9, hurdle_height=0.2)


def test_state_rejects_mismatched_ids():
    spec, ids, model, _ = build("gap", 2, "cpu")
    with pytest.raises(ValueError, match="shape_ids must hold 2"):
        CourseState(model, spec, ids[:1])
    with pytest.raises(ValueError, match="static boxes"):
        CourseState(model, spec, [0, 1])
    with pytest.raises(ValueError, match="out of range"):
        CourseState(model, spec, [1, 7])


@pytest.mark.parametrize("use_mujoco_contacts", [True, False])
def test_solver_sees_moved_gap(device, use_mujoco_contacts):
    # Both bodies start 5 cm above the ground at x = 1.5; world 0's gap then moves under its body.
    _, _, model, state = build("gap", 2, device, body_x=1.5)
    solver = newton.solvers.SolverMuJoCo(model, use_mujoco_contacts=use_mujoco_contacts)
    pipeline = None if use_mujoco_contacts else newton.CollisionPipeline(model)
    contacts = None if pipeline is None else pipeline.contacts()
    state.apply_and_notify(solver, 1.2, 0.9, env_mask=np.array([True, False]))

    s0, s1, control = model.state(), model.state(), model.control()
    dt = 0.005
    for _ in range(int(1.0 / dt)):
        if pipeline is not None:
            pipeline.collide(s0, contacts)
        solver.step(s0, s1, control, contacts, dt)
        s0, s1 = s1, s0
    z = s0.body_q.numpy()[:, 2]
    assert z[0] < -0.2
    assert z[1] == pytest.approx(0.1, abs=0.01)
