"""Batched LiDAR: ray layout, analytic readings, agreement with Newton's ray caster, isolation."""

import newton
import numpy as np
import pytest
import torch
import warp as wp

from agile_newton.course import CourseState, add_course, make_course
from agile_newton.lidar import MAX_RANGE, MOUNT_OFFSET, Lidar, ray_angles, ray_directions

DOWN = 0  # elevation row 0, azimuth column 0
FORWARD = 200  # elevation row 10 (0 deg), azimuth column 0
MOUNT = np.asarray(MOUNT_OFFSET)


def build(task, num_envs, device):
    """Per world: a trunk-like body whose box encloses the sensor (hidden from the BVH), then the course."""
    spec = make_course(task)
    world = newton.ModelBuilder()
    trunk = world.add_body()
    world.add_shape_box(trunk, hx=0.2, hy=0.1, hz=0.1, cfg=newton.ModelBuilder.ShapeConfig(is_visible=False))
    ids = add_course(world, spec)
    scene = newton.ModelBuilder()
    scene.replicate(world, num_envs)
    model = scene.finalize(device=device)
    state = CourseState(model, spec, ids)
    return spec, model, state, Lidar(model, state.shape_ids), model.state()


def quat_z(angle):
    return np.array([0.0, 0.0, np.sin(0.5 * angle), np.cos(0.5 * angle)])


def rotate(q, v):
    """Rotate vectors v [..., 3] by unit quaternions q [..., 4] (x, y, z, w)."""
    u, w = q[..., :3], q[..., 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def scan(lidar, body_state, positions, quats):
    """Place each world's body, scan, and return a copy of the depths, shape [num_envs, ray_count]."""
    body_state.body_q.assign(np.concatenate([positions, quats], axis=1).astype(np.float32))
    return lidar.compute(body_state.body_q).numpy().copy()


def level(body_pos):
    body_pos = np.atleast_2d(np.asarray(body_pos, dtype=np.float64))
    return body_pos, np.tile([0.0, 0.0, 0.0, 1.0], (len(body_pos), 1))


def test_ray_layout():
    az, el = ray_angles()
    assert az.shape == el.shape == (400,)
    np.testing.assert_allclose(el[:20], -0.5 * np.pi)
    assert el[FORWARD] == 0.0 and az[FORWARD] == 0.0
    np.testing.assert_allclose([az[205], az[210], az[215]], [0.5 * np.pi, np.pi, 1.5 * np.pi])
    np.testing.assert_allclose(el[::20], np.deg2rad(np.arange(-90, 90, 9)))
    d = ray_directions()
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    np.testing.assert_allclose(d[DOWN], [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(d[FORWARD], [1.0, 0.0, 0.0])
    np.testing.assert_allclose(d[205], [0.0, 1.0, 0.0], atol=1e-12)
    with pytest.raises(ValueError, match="azimuth_count"):
        ray_angles(azimuth_count=0)


def test_output_is_a_torch_view(device):
    _, model, _, lidar, body_state = build("gap", 2, device)
    out = lidar.compute(body_state.body_q)
    assert out is lidar.depth and out.shape == (2, 400) and out.dtype == wp.float32
    t = wp.to_torch(out)
    assert t.shape == (2, 400) and t.dtype == torch.float32 and t.data_ptr() == out.ptr


def test_flat_ground_gap_and_hurdle(device):
    _, _, _, lidar, body_state = build("hurdle", 1, device)
    # Level body over flat ground: every straight-down ray reads the sensor height.
    h = 0.3
    d = scan(lidar, body_state, *level([0.4, 0.2, h - MOUNT[2]]))
    np.testing.assert_allclose(d[0, :20], h / MAX_RANGE, atol=1e-4)
    # The sensor is inside the body's own box: the robot is not seen.
    assert d.min() > 0.0
    # Hurdle (front face at 2.225 - 0.05 m) straight ahead of a sensor below its 0.2 m top.
    sensor = np.array([1.0, 0.0, 0.12])
    d = scan(lidar, body_state, *level(sensor - MOUNT))
    np.testing.assert_allclose(d[0, FORWARD], (2.175 - sensor[0]) / MAX_RANGE, atol=1e-4)
    np.testing.assert_allclose(d[0, 210], 1.0)  # backwards: nothing at sensor height
    # Over the hurdle's gap (beside the wall) the straight-down ray reads more than the height.
    d = scan(lidar, body_state, *level(np.array([2.05, 0.0, h]) - MOUNT))
    assert d[0, DOWN] > h / MAX_RANGE + 0.1

    _, _, _, lidar, body_state = build("gap", 1, device)
    d = scan(lidar, body_state, *level(np.array([2.45, 0.0, h]) - MOUNT))
    np.testing.assert_allclose(d[0, :20], 1.0)  # nothing under the gap


def test_yaw_rotates_the_scan(device):
    _, _, _, lidar, body_state = build("hurdle", 1, device)
    sensor = np.array([1.0, 0.3, 0.12])
    straight = scan(lidar, body_state, *level(sensor - MOUNT)).reshape(20, 20)
    q = quat_z(0.5 * np.pi)[None]
    yawed = scan(lidar, body_state, sensor[None] - rotate(q, MOUNT), q).reshape(20, 20)
    # Yawing by +90 deg turns body azimuth column j to world column j + 5.
    np.testing.assert_allclose(yawed, np.roll(straight, -5, axis=1), atol=1e-5)
    np.testing.assert_allclose(yawed[10, 15], (2.175 - sensor[0]) / MAX_RANGE, atol=1e-4)
    assert straight[10, 0] < 1.0 and yawed[10, 0] == 1.0


def random_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_matches_newton_intersect_ray(device):
    num_envs, pose_count = 3, 100
    _, model, state, lidar, body_state = build("hurdle", num_envs, device)
    state.apply([2.0, 2.6, 3.1], [0.45, 0.9, 0.3], hurdle_height=np.array([0.2, 0.1, 0.15]))
    model.bvh_refit_shapes(body_state)
    rng = np.random.default_rng(7)
    rays = lidar.ray_directions.numpy().astype(np.float64)
    ours, origins, directions = [], [], []
    for _ in range(pose_count):
        # Sensors above the hurdles' tops, so never inside a box.
        sensor = rng.uniform([-1.5, -1.5, 0.25], [8.5, 1.5, 1.5], size=(num_envs, 3))
        q = random_quats(rng, num_envs)
        ours.append(scan(lidar, body_state, sensor - rotate(q, MOUNT), q))
        origins.append(np.repeat(sensor, len(rays), axis=0))
        directions.append(rotate(np.repeat(q, len(rays), axis=0), np.tile(rays, (num_envs, 1))))
    ours = np.stack(ours)  # [pose, world, ray]
    count = pose_count * num_envs * len(rays)
    dist = wp.empty(count, dtype=float, device=device)
    newton.intersect_ray(
        model,
        ray_origins=wp.array(np.concatenate(origins), dtype=wp.vec3, device=device),
        ray_directions=wp.array(np.concatenate(directions), dtype=wp.vec3, device=device),
        ray_worlds=wp.array(
            np.tile(np.repeat(np.arange(num_envs), len(rays)), pose_count), dtype=wp.int32, device=device
        ),
        out_dist=dist,
    )
    dist = dist.numpy().reshape(ours.shape)
    reference = np.where(dist < 0.0, 1.0, np.minimum(dist / MAX_RANGE, 1.0))
    np.testing.assert_allclose(ours, reference, atol=1e-4)
    assert 0.1 < np.mean(ours < 1.0) < 0.9  # both hits and misses are exercised


def test_worlds_are_isolated(device):
    _, model, state, lidar, body_state = build("gap", 2, device)
    # Both worlds overlap in space; only world 1's ground lies under the sensors.
    state.apply([2.0, 4.0], [0.9, 0.9])
    h = 0.3
    d = scan(lidar, body_state, *level(np.tile([2.45, 0.0, h], (2, 1)) - MOUNT))
    np.testing.assert_allclose(d[0, :20], 1.0)
    np.testing.assert_allclose(d[1, :20], h / MAX_RANGE, atol=1e-4)
    # A course change in world 1 alone leaves world 0's scan as it was.
    before = d[0].copy()
    state.apply([2.0, 2.1], [0.9, 0.2], env_mask=np.array([False, True]))
    np.testing.assert_array_equal(lidar.compute(body_state.body_q).numpy()[0], before)


def test_masked_scan_updates_only_masked_envs(device):
    _, _, _, lidar, body_state = build("gap", 2, device)
    first = scan(lidar, body_state, *level([[0.0, 0.0, 0.3], [0.0, 0.0, 0.3]]))
    body_state.body_q.assign(np.array([[0.0, 0.0, 0.5, 0, 0, 0, 1]] * 2, np.float32))
    mask = wp.array([False, True], dtype=wp.bool, device=device)
    d = lidar.compute(body_state.body_q, env_mask=mask).numpy()
    np.testing.assert_array_equal(d[0], first[0])
    assert d[1, DOWN] == pytest.approx((0.5 + MOUNT[2]) / MAX_RANGE, abs=1e-4)


def test_boxes_with_the_worlds_axes_share_the_rays_divisions_to_the_bit(device):
    """The course's boxes have the world's axes: the scan's shortcuts for them (no turn into each
    box's frame, one set of divisions per ray; no test at all of a ray that does not point down
    where the boxes lie below the sensor) read every depth as the box-by-box path does."""
    from kernels.lidar import FRAME_ALIGNED, FRAME_ALIGNED_BELOW, lidar_scan

    _, model, _, lidar, body_state = build("hurdle", 64, device)
    rng = np.random.default_rng(0)
    x, y, z = rng.uniform(-0.5, 6.5, 64), rng.uniform(-1.0, 1.0, 64), rng.uniform(0.05, 0.6, 64)
    positions = np.column_stack([x, y, z])
    quats = rng.normal(size=(64, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    quats[:8] = [0.0, 0.0, 0.0, 1.0]  # level, so that rays run parallel to the boxes' faces
    shortcut = scan(lidar, body_state, positions, quats)
    frames = lidar._aligned.numpy()
    assert set(frames) == {FRAME_ALIGNED, FRAME_ALIGNED_BELOW}  # some sensors under the hurdle's top
    box_by_box = wp.zeros_like(lidar.depth)
    frames = [lidar._sensor_rotation, lidar._box_rotation, lidar._box_origin, wp.zeros_like(lidar._aligned)]
    shape = [lidar.course_shape_ids, model.shape_scale, lidar.max_range, lidar._all_envs]
    wp.launch(lidar_scan, dim=lidar.depth.shape, inputs=[*frames, lidar.ray_directions, *shape],
              outputs=[box_by_box], device=device)
    assert 0.0 < (shortcut < 1.0).mean() < 1.0
    np.testing.assert_array_equal(shortcut, box_by_box.numpy())


def test_rejects_bad_options():
    _, model, state, _, _ = build("gap", 2, "cpu")
    with pytest.raises(ValueError, match="course_shape_ids"):
        Lidar(model, wp.zeros((3, 2), dtype=wp.int32, device="cpu"))
    with pytest.raises(ValueError, match="max_range"):
        Lidar(model, state.shape_ids, max_range=0.0)
    with pytest.raises(ValueError, match="sensor_body"):
        Lidar(model, state.shape_ids, sensor_body=1)
    with pytest.raises(ValueError, match="body_q"):
        Lidar(model, state.shape_ids).compute(wp.zeros(3, dtype=wp.transform, device="cpu"))
