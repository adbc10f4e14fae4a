"""Episode diagnostics of the training env: clearing the gap, edge speed, flight, and their plot."""

import csv
import dataclasses
import math

import numpy as np
import torch

from agile_newton.env import MentorEnv
from agile_newton.task import GAP_SIZE_BINS, TaskConfig, UniformCurriculum, final_task, fixed
from train import plot, stage_metrics


def _task(gap_start: float, gap_size: float, seconds: float) -> TaskConfig:
    return TaskConfig(
        gap_start=UniformCurriculum(low=gap_start, high=fixed(gap_start)),
        gap_size=UniformCurriculum(low=gap_size, high=fixed(gap_size)),
        episode_seconds=seconds,
    )


def _first_episodes(env: MentorEnv) -> dict[str, torch.Tensor]:
    """Zero actions (the TG's trot) until every env has ended one episode; the info at each end."""
    env.reset(seed=0)
    ended = torch.zeros(env.num_envs, dtype=torch.bool)
    at_end: dict[str, torch.Tensor] = {}
    while not ended.all():
        _, _, terminated, truncated, info = env.step(torch.zeros(env.num_envs, env.action_dim))
        new = (terminated | truncated) & ~ended
        for key in ("cleared_gap", "edge_speed", "longest_flight", "fell_into_gap"):
            at_end.setdefault(key, info[key].clone())
            at_end[key] = torch.where(new, info[key], at_end[key])
        ended |= new
    return at_end


def test_a_trot_over_a_crack_clears_it_and_a_wide_gap_is_not_cleared():
    crack = _first_episodes(MentorEnv(2, task=_task(1.0, 0.05, 2.5)))
    assert crack["cleared_gap"].all()
    assert torch.isfinite(crack["edge_speed"]).all() and (crack["edge_speed"] > 0.3).all()
    wide = MentorEnv(2, population=2, task=_task(1.0, 0.8, 2.5))
    ends = _first_episodes(wide)
    assert ends["fell_into_gap"].all() and not ends["cleared_gap"].any()
    stats = wide.episode_statistics()
    np.testing.assert_array_equal(stats["cleared_gap_rate"], [0.0, 0.0])
    np.testing.assert_array_equal(stats["reached_gap_rate"], [1.0, 1.0])
    bins = stats["cleared_gap_rate_by_size"]
    assert bins.shape == (2, len(GAP_SIZE_BINS))
    assert np.isnan(bins[:, :-1]).all() and (bins[:, -1] == 0.0).all()  # 0.8 m is in the last bin
    assert np.all(stats["longest_flight"] < 0.05)  # a trot keeps a foot down
    assert np.isnan(wide.episode_statistics()["cleared_gap_rate"]).all()  # cleared by the call


def test_an_episode_that_ends_before_the_gap_has_not_reached_it():
    env = MentorEnv(2, population=2, task=_task(5.0, 0.3, 0.3))
    ends = _first_episodes(env)
    assert torch.isnan(ends["edge_speed"]).all()
    stats = env.episode_statistics()
    np.testing.assert_array_equal(stats["reached_gap_rate"], [0.0, 0.0])
    assert np.isnan(stats["edge_speed"]).all()


def test_flight_is_no_foot_near_the_ground():
    env = MentorEnv(1, task=_task(2.0, 0.8, 4.0))
    env.reset(seed=0)
    assert env._in_flight().all()  # spawned 0.30 m up: the feet hang a few cm above the ground
    for _ in range(50):
        env.step(torch.zeros(1, env.action_dim))
    assert not env._in_flight().any()  # trotting: a foot on the ground
    body_q = env._body_q  # the same feet, moved along x so that the trunk is over the gap
    body_q[..., 0] += 2.4 - body_q[:, :1, 0]
    assert env._in_flight().all()  # no ground under any foot


def test_diagnostics_figure_from_metrics(tmp_path):
    out = tmp_path / "stage_1"
    out.mkdir()
    fields = list(stage_metrics.METRIC_FIELDS)
    with (out / "metrics.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        for it in range(3):
            for p in range(2):
                writer.writerow(
                    {
                        **{k: 0.1 * it for k in fields},
                        "iteration": it,
                        "member": p,
                        "env_steps": (it + 1) * 100,
                        "eval_return": math.nan,
                    }
                )
    paths = plot.plot_run(tmp_path)
    assert [p.name for p in paths] == ["returns.png", "success.png", "diagnostics.png", "learning.png"]
    assert all(p.read_bytes().startswith(b"\x89PNG") for p in paths)


def test_diagnostics_figure_only_of_what_was_measured(tmp_path):
    out = tmp_path / "stage_1"
    out.mkdir()
    fields = list(stage_metrics.METRIC_FIELDS)
    diagnostics = {name for name, _, _ in plot.DIAGNOSTICS} | {f for f in fields if f.startswith("cleared_")}

    def write(measured: set[str]) -> None:
        with (out / "metrics.csv").open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            for it in range(3):
                row = {k: math.nan if k in diagnostics - measured else 0.5 for k in fields}
                writer.writerow({**row, "iteration": it, "member": 0, "env_steps": (it + 1) * 100})

    write(set())  # no episode ended: nothing to draw
    assert plot.plot_diagnostics(plot.read_run(tmp_path), path=tmp_path / "d.png") is None
    write({"edge_speed"})
    assert plot.plot_diagnostics(plot.read_run(tmp_path), path=tmp_path / "d.png") == tmp_path / "d.png"


def test_training_episodes_may_last_longer_than_evaluations():
    task = dataclasses.replace(_task(2.0, 0.3, 0.05), training_episode_seconds=0.08)
    env = MentorEnv(1, task=task)
    assert env.max_episode_steps == round(0.08 / env.dt)
    assert MentorEnv(1, task=final_task(task)).max_episode_steps == round(0.05 / env.dt)


def test_running_start_puts_episodes_before_the_gap_at_speed_and_evaluations_at_rest():
    task = dataclasses.replace(_task(2.5, 0.5, 4.0), running_start=1.0)
    env = MentorEnv(4, task=task)
    env.reset(seed=0)
    x, vx = env._q[:, 0], env._qd[:, 0]
    assert ((x >= 2.5 - 0.8) & (x <= 2.5 - 0.3)).all()
    assert ((vx >= 0.8) & (vx <= 1.5)).all()
    assert final_task(task).running_start == 0.0
    standing = MentorEnv(2, task=_task(2.5, 0.5, 4.0))
    standing.reset(seed=0)
    assert (standing._q[:, 0] == 0.0).all() and (standing._qd[:, 0] == 0.0).all()
