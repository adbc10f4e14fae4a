"""The near edge located with the LiDAR (:class:`agile_newton.edge_sensing.LidarEdge`), and the leap
program that reads it where the mentor is dropped out."""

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


def _scanner():
    return SimpleNamespace(
        ray_directions=wp.array(ray_directions(), dtype=wp.vec3, device="cpu"),
        mount=wp.transform(wp.vec3(*MOUNT_OFFSET), wp.quat_identity()),
        max_range=MAX_RANGE,
    )


def _scan(x: float, height: float, gap: tuple[float, float] | None) -> torch.Tensor:
    """Depths of a level trunk at (x, height) over a flat surface with a bottomless gap (or none)."""
    u = ray_directions()
    sensor = np.array([x, 0.0, height]) + np.array(MOUNT_OFFSET)
    t = np.where(u[:, 2] < 0.0, sensor[2] / np.maximum(-u[:, 2], 1e-9), np.inf)
    cross = sensor[0] + t * u[:, 0]
    depth = np.minimum(t / MAX_RANGE, 1.0)
    if gap is not None:
        depth = np.where((cross >= gap[0]) & (cross <= gap[1]), 1.0, depth)
    return torch.tensor(depth, dtype=torch.float32)[None]


def _pose(x: float, height: float) -> torch.Tensor:
    return torch.tensor([[x, 0.0, height, 0.0, 0.0, 0.0, 1.0]], dtype=torch.float32)


def test_the_nearest_crossing_over_a_hole_closes_on_the_edge():
    edge = LidarEdge(_scanner(), 1, device="cpu")
    assert edge.edge.item() == math.inf
    edge.update(_pose(0.0, 0.3), _scan(0.0, 0.3, None))
    assert edge.edge.item() == math.inf  # a flat surface: no edge seen
    estimates = []
    for x in np.arange(0.0, 1.8, 0.02):
        edge.update(_pose(x, 0.3), _scan(x, 0.3, (2.0, 2.5)))
        estimates.append(edge.edge.item())
    assert all(e >= 2.0 for e in estimates)  # a bound from beyond the edge
    assert np.all(np.diff(estimates) <= 0.0)
    assert estimates[-1] < 2.02  # closed on it as the rays swept the surface
    assert math.isfinite(estimates[0])  # seen from 2 m before it


def test_a_masked_update_and_a_partial_reset_touch_only_their_envs():
    edge = LidarEdge(_scanner(), 2, device="cpu")
    scan = torch.cat((_scan(1.0, 0.3, (2.0, 2.5)), _scan(1.0, 0.3, (2.0, 2.5))))
    pose = torch.cat((_pose(1.0, 0.3), _pose(1.0, 0.3)))
    edge.update(pose, scan, torch.tensor([True, False]))
    assert math.isfinite(edge.edge[0].item()) and edge.edge[1].item() == math.inf
    edge.update(pose, scan)
    edge.reset(torch.tensor([False, True]))
    assert math.isfinite(edge.edge[0].item()) and edge.edge[1].item() == math.inf


@pytest.mark.slow
def test_without_the_mentor_the_program_fires_where_the_course_edge_fires_it():
    """Stage 3's dropped mentor: the program reads the LiDAR's edge, and fires at its trigger
    distance from the gap within the estimate's error and a step's travel, as it does on the course's
    edge (stage 2, the same gap starts)."""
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
        errors = []
        for _ in range(300):
            waiting = env.leap.trigger_step < 0
            _, _, _, _, info = env.step(zero)
            if stage == "3":
                near = waiting & (gap_start - info["trunk_x"] < 1.5)
                errors.append((env.leap_edge.edge - gap_start)[near])
            fired_x = torch.where(waiting & (env.leap.trigger_step >= 0), info["trunk_x"], fired_x)
            if not torch.isnan(fired_x).any():
                break
        past = fired_x - (gap_start - env.leap.trigger_distance)  # how far past the trigger point
        assert past.min() >= 0.0 and past.max() < (0.03 if stage == "2" else 0.06), (stage, past)
    errors = torch.cat(errors)
    assert len(errors) and errors.min() >= 0.0 and errors.max() < 0.03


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
        assert (env.leap_edge is not None) == (name != "course")
        zero = torch.zeros(4, env.action_dim)
        for _ in range(300):
            env.step(zero)
            if (env.leap.trigger_step >= 0).all():
                break
        fired[name] = env.leap.trigger_step.clone()
    assert (fired["stage2"] >= 0).all()
    assert torch.equal(fired["stage2"], fired["stage3"])
    assert not torch.equal(fired["course"], fired["stage3"])
