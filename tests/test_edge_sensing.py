"""The gap's edges located with the LiDAR in the robot's frame (:class:`agile_newton.edge_sensing.LidarEdge`),
and the leap program that reads them where the mentor is dropped out."""

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import warp as wp

from agile_newton.edge_sensing import LidarEdge
from agile_newton.lidar import MAX_RANGE, MOUNT_OFFSET, ray_directions

PROGRAM = Path(__file__).resolve().parents[1] / "results" / "phase_sync" / "search_sync" / "best.json"
DT = 0.01
LEVEL = torch.zeros(1, 5)  # a level trunk: roll, pitch and rates 0


def _scanner():
    return SimpleNamespace(
        ray_directions=wp.array(ray_directions(), dtype=wp.vec3, device="cpu"),
        mount=wp.transform(wp.vec3(*MOUNT_OFFSET), wp.quat_identity()),
        max_range=MAX_RANGE,
    )


def _scan(x: float, height: float, gap: tuple[float, float] | None, *, wall: bool = False) -> torch.Tensor:
    """Depths of a level trunk at (x, height) over a flat surface with a gap (or none).

    Without ``wall`` the gap is bottomless and its far side has no face; with it the far side is a
    box whose face at the far edge goes 1 m down.
    """
    u = ray_directions()
    sensor = np.array([x, 0.0, height]) + np.array(MOUNT_OFFSET)
    t = np.where(u[:, 2] < 0.0, sensor[2] / np.maximum(-u[:, 2], 1e-9), np.inf)
    cross = sensor[0] + t * u[:, 0]
    if gap is not None:
        over = (cross >= gap[0]) & (cross <= gap[1])
        t_wall = np.where(u[:, 0] > 0.0, (gap[1] - sensor[0]) / np.maximum(u[:, 0], 1e-9), np.inf)
        wall_z = sensor[2] + np.where(np.isfinite(t_wall), t_wall, 0.0) * u[:, 2]
        on_wall = wall & over & (wall_z > -1.0)
        t = np.where(over, np.where(on_wall, t_wall, np.inf), t)
    depth = np.minimum(t / MAX_RANGE, 1.0)
    return torch.tensor(depth, dtype=torch.float32)[None]


def test_the_distance_ahead_closes_on_the_near_edge_and_the_far_edge_is_bounded_from_below():
    edge = LidarEdge(_scanner(), 1, dt=DT, device="cpu")
    assert edge.distance.item() == math.inf and edge.far_distance.item() == math.inf
    edge.update(LEVEL, _scan(0.0, 0.3, None), torch.zeros(1))
    assert edge.distance.item() == math.inf  # a flat surface: no edge seen
    errors, far_errors = [], []
    for x in np.arange(0.0, 1.8, 0.02):  # the trunk moves 2 cm per scan; the travel says so
        edge.update(LEVEL, _scan(x, 0.3, (2.0, 2.5)), torch.full((1,), 0.02 if x > 0 else 0.0))
        errors.append(edge.distance.item() - (2.0 - x))
        far_errors.append(edge.far_distance.item() - (2.5 - x))
    assert math.isfinite(errors[0])  # seen from 2 m before it
    assert all(e >= -1e-4 for e in errors)  # a bound from beyond
    assert errors[-1] < 0.02  # closed on it as the rays swept the surface
    # the far edge: beyond the near one, and short of it (the farthest hole seen before ground beyond)
    assert all(f <= 1e-4 for f in far_errors) and far_errors[-1] > -0.1
    assert edge.far_distance.item() > edge.distance.item()
    assert math.isnan(edge.face_speed.item())  # a bottomless gap: no face to range


def test_a_travel_that_runs_ahead_is_held_back_by_the_ground_the_scan_sees():
    edge = LidarEdge(_scanner(), 1, dt=DT, device="cpu")
    for x in np.arange(0.0, 1.6, 0.02):  # the travel says 4 cm per scan, the trunk moves 2
        edge.update(LEVEL, _scan(x, 0.3, (2.0, 2.5)), torch.full((1,), 0.04 if x > 0 else 0.0))
    # within the scan's bracket of the edge, though the odometry alone would be 1.6 m short
    assert abs(edge.distance.item() - (2.0 - x)) < 0.5


def test_the_far_walls_range_rate_is_the_speed_and_carries_the_distance():
    edge = LidarEdge(_scanner(), 1, dt=DT, device="cpu")
    speed = 1.5
    wrong_travel = torch.full((1,), 0.05)  # what the leg odometry says: 5 m/s
    seen = []
    for k, x in enumerate(np.arange(0.8, 1.6, speed * DT)):
        edge.update(LEVEL, _scan(x, 0.3, (2.0, 2.9), wall=True), wrong_travel if k else torch.zeros(1))
        seen.append(edge.face_speed.item())
        assert edge.distance.item() - (2.0 - x) >= -1e-3  # the wall's range gives the travel
    measured = [v for v in seen if math.isfinite(v)]
    assert len(measured) > len(seen) // 2
    assert np.allclose(measured, speed, atol=0.02)


def test_a_masked_update_and_a_partial_reset_touch_only_their_envs():
    edge = LidarEdge(_scanner(), 2, dt=DT, device="cpu")
    scan = torch.cat((_scan(1.0, 0.3, (2.0, 2.5)), _scan(1.0, 0.3, (2.0, 2.5))))
    imu, travel = LEVEL.expand(2, 5), torch.zeros(2)
    edge.update(imu, scan, travel, torch.tensor([True, False]))
    assert math.isfinite(edge.distance[0].item()) and edge.distance[1].item() == math.inf
    edge.update(imu, scan, travel)
    edge.reset(torch.tensor([False, True]))
    assert math.isfinite(edge.distance[0].item()) and edge.distance[1].item() == math.inf


def test_a_pitched_trunk_places_the_edge_with_the_imus_pitch():
    """A nose-down trunk's rays rotated back with the IMU's pitch see the edge where a level one does."""
    from agile_newton.rotation import quat_rotate

    pitch = 0.15
    quat = torch.tensor([0.0, math.sin(pitch / 2), 0.0, math.cos(pitch / 2)])
    u = torch.as_tensor(ray_directions(), dtype=torch.float32)
    world = quat_rotate(quat.expand(len(u), 4), u).numpy()  # the rays of the pitched scanner
    mount = quat_rotate(quat, torch.tensor(MOUNT_OFFSET)).numpy()
    sensor = np.array([1.0, 0.0, 0.3]) + mount
    t = np.where(world[:, 2] < 0.0, sensor[2] / np.maximum(-world[:, 2], 1e-9), np.inf)
    cross = sensor[0] + t * world[:, 0]
    t = np.where((cross >= 2.0) & (cross <= 2.5), np.inf, t)
    depth = torch.tensor(np.minimum(t / MAX_RANGE, 1.0), dtype=torch.float32)[None]
    imu = torch.tensor([[0.0, pitch, 0.0, 0.0, 0.0]])
    edge = LidarEdge(_scanner(), 1, dt=DT, device="cpu")
    edge.update(imu, depth, torch.zeros(1))
    level = LidarEdge(_scanner(), 1, dt=DT, device="cpu")
    level.update(LEVEL, _scan(1.0, 0.3, (2.0, 2.5)), torch.zeros(1))
    assert 1.0 <= edge.distance.item() < 1.3 and 1.0 <= level.distance.item() < 1.3
    assert abs(edge.bounds(imu, depth).upper.item() - 1.0) < 0.3


@pytest.mark.slow
def test_without_the_mentor_the_program_fires_where_the_course_edge_fires_it():
    """Stage 3's dropped mentor: the program reads the LiDAR's edge in the robot's frame, and fires at
    its trigger distance from the gap within the estimate's error and a step's travel, as it does on
    the course's edge (stage 2, the same gap starts)."""
    from agile_newton.env import MentorEnv
    from agile_newton.search.program_file import prior_config
    from agile_newton.task import make_task

    config = prior_config(PROGRAM)
    for stage in ("2", "3"):
        env = MentorEnv(4, task=make_task(stage, gap_size=0.5), seed=5, pmtg_config=config)
        env.set_progress(1.0)  # stage 3: dropout 1
        env.reset(seed=5)
        gap_start = wp.to_torch(env.course.gap_start).clone()
        zero = torch.zeros(4, env.action_dim)
        fired_x = torch.full((4,), math.nan)
        errors, close = [], []
        for _ in range(300):
            waiting = env.leap.trigger_step < 0
            _, _, _, _, info = env.step(zero)
            if stage == "3":
                ahead = gap_start - info["trunk_x"]
                error = env.sensor_view.edge_distance - ahead
                errors.append(error[waiting & (ahead < 1.5)])
                close.append(error[waiting & (ahead < 0.7)])
            fired_x = torch.where(waiting & (env.leap.trigger_step >= 0), info["trunk_x"], fired_x)
            if not torch.isnan(fired_x).any():
                break
        past = fired_x - (gap_start - env.leap.trigger_distance)  # how far past the trigger point
        assert past.min() >= -0.01 and past.max() < (0.03 if stage == "2" else 0.06), (stage, past)
    # carried by the travel, it runs up to 10 cm short 1.5 m out, and within 3 cm near the trigger
    errors, close = torch.cat(errors), torch.cat(close)
    assert len(errors) and errors.min() >= -0.12 and errors.max() < 0.06, (errors.min(), errors.max())
    assert len(close) and close.abs().max() < 0.03, close.abs().max()


@pytest.mark.slow
def test_a_program_on_the_lidar_edge_fires_with_the_mentor_where_it_fires_without_it():
    """``LeapPrior.lidar_edge``: with the mentor given (stage 2) the program reads the LiDAR's edge
    as stage 3 does, so from the same starts it fires at the same steps; on the course's edge it does
    not wait for the scan's estimate."""
    import dataclasses

    from agile_newton.env import MentorEnv
    from agile_newton.search.program_file import prior_config
    from agile_newton.task import make_task

    course_edge = prior_config(PROGRAM)
    lidar_edge = dataclasses.replace(course_edge, leap=dataclasses.replace(course_edge.leap, lidar_edge=True))
    fired = {}
    for name, stage, config in (("stage2", "2", lidar_edge), ("stage3", "3", course_edge),
                                ("course", "2", course_edge)):
        env = MentorEnv(4, task=make_task(stage, gap_size=0.5), seed=5, pmtg_config=config)
        env.set_progress(1.0)
        env.reset(seed=5)
        zero = torch.zeros(4, env.action_dim)
        for _ in range(300):
            env.step(zero)
            if (env.leap.trigger_step >= 0).all():
                break
        fired[name] = env.leap.trigger_step.clone()
    assert (fired["stage2"] >= 0).all()
    assert torch.equal(fired["stage2"], fired["stage3"])
    assert not torch.equal(fired["course"], fired["stage3"])


def _same_bits(a: torch.Tensor, b: torch.Tensor) -> bool:
    """Whether ``a`` and ``b`` hold the same floats to the bit (NaN as NaN, whatever its payload)."""
    nan = torch.isnan(a)
    if not torch.equal(nan, torch.isnan(b)):
        return False
    if not a.dtype.is_floating_point:
        return torch.equal(a, b)
    return torch.equal(torch.where(nan, 0.0, a).view(torch.int32), torch.where(nan, 0.0, b).view(torch.int32))


def _state(edge: LidarEdge) -> dict[str, torch.Tensor]:
    names = ("distance", "far_distance", "face", "face_speed", "_face_age")
    return {name: getattr(edge, name).clone() for name in names}


def _assert_same(kernels: LidarEdge, reference: LidarEdge, imu, depth, where: str) -> None:
    for name, value in _state(kernels).items():
        assert _same_bits(value, getattr(reference, name)), (where, name)
    ours, theirs = kernels.bounds(imu, depth), reference.bounds(imu, depth)
    for name in ("upper", "lower", "beyond", "last_hole", "face"):
        assert _same_bits(getattr(ours, name), getattr(theirs, name)), (where, "bounds", name)


def test_the_kernels_carry_the_estimate_as_the_torch_formulation_does_to_the_bit():
    """The Warp kernels against the torch formulation they replaced (``tests/edge_sensing_reference.py``),
    on the same scans: drawn ones over gaps with and without a far wall, pitched, rolled, with misses,
    NaN and infinite readings, masked updates and resets, and a trotting env's own scans over the gap
    and the hurdle with their IMU and odometry."""
    from agile_newton.env import MentorEnv
    from agile_newton.task import make_task
    from tests.edge_sensing_reference import TorchLidarEdge

    rng = np.random.default_rng(0)
    n = 24
    kernels, reference = (cls(_scanner(), n, dt=DT, device="cpu") for cls in (LidarEdge, TorchLidarEdge))
    start = rng.uniform(0.0, 1.5, n)
    for k in range(60):
        x = start + 0.015 * k
        scans = [_scan(float(x[i]), 0.3 + 0.05 * (i % 3), (2.0, 2.3 + 0.1 * (i % 7)), wall=i % 2 == 0)
                 for i in range(n)]
        depth = torch.cat(scans)
        depth[3, rng.integers(0, 400, 20)] = torch.tensor([math.nan, math.inf] * 10)
        depth[5] = torch.where(torch.rand(400) < 0.2, 1.0, depth[5])
        imu = torch.as_tensor(rng.normal(0.0, 0.05, (n, 5)), dtype=torch.float32)
        imu[:4] = 0.0
        travel = torch.as_tensor(rng.normal(0.015, 0.01, n), dtype=torch.float32)
        travel[7] = math.nan
        mask = None if k % 5 else torch.as_tensor(rng.random(n) < 0.5)
        for edge in (kernels, reference):
            edge.update(imu, depth, travel, mask)
            if k == 30:
                edge.reset(torch.arange(n) % 4 == 1)
        _assert_same(kernels, reference, imu, depth, f"drawn scan {k}")
    assert torch.isfinite(kernels.distance).sum() > n // 2 and torch.isfinite(kernels.face_speed).any()
    for course in ("gap", "hurdle"):
        env = MentorEnv(8, task=make_task("2", course), seed=1)
        env.set_progress(1.0)
        env.reset(seed=1)
        pair = (LidarEdge, TorchLidarEdge)
        kernels, reference = (cls(env.lidar, 8, dt=env.dt, device="cpu") for cls in pair)
        action = torch.zeros(8, env.action_dim)
        for k in range(120):
            env.step(action)
            view = env.sensor_view
            travel = env.sensors.odometry.speed * env.dt
            for edge in (kernels, reference):
                edge.update(view.imu, view.lidar, travel)
            _assert_same(kernels, reference, view.imu, view.lidar, f"{course} step {k}")
        assert torch.isfinite(kernels.distance).all()
