"""Replayed starts (``TaskConfig.replay_starts``): episodes that start from a state an earlier
episode of the same member stored near its gap, and the per-member bank that holds them."""

import dataclasses

import numpy as np
import pytest
import torch

from agile_newton.action_layout import GAIT_DIM
from agile_newton.leap_program import LeapFamily
from agile_newton.pmtg import LeapPrior, PMTGConfig
from agile_newton.state_bank import StateBank
from agile_newton.task import final_task, make_task


def test_the_bank_keeps_each_members_last_rows():
    bank = StateBank(2, 1, device="cpu", capacity=3)
    rows, stored = bank.sample(torch.tensor([0, 1]), torch.tensor([0.5, 0.5]))
    assert not stored.any()
    bank.add(torch.tensor([0, 1, 0]), torch.tensor([[1.0], [10.0], [2.0]]))
    bank.add(torch.tensor([0, 0]), torch.tensor([[3.0], [4.0]]))  # 4 overwrites 1
    assert bank.written.tolist() == [4, 1]
    assert sorted(bank.rows[0, :, 0].tolist()) == [2.0, 3.0, 4.0] and bank.rows[1, 0, 0] == 10.0
    u = torch.linspace(0.0, 0.999, 30)
    rows, stored = bank.sample(torch.zeros(30, dtype=torch.long), u)
    assert stored.all() and set(rows[:, 0].tolist()) == {2.0, 3.0, 4.0}
    rows, stored = bank.sample(torch.ones(30, dtype=torch.long), u)
    assert stored.all() and set(rows[:, 0].tolist()) == {10.0}


def test_evaluations_never_replay():
    task = dataclasses.replace(make_task("1"), replay_starts=1.0)
    assert final_task(task).replay_starts == 0.0
    with pytest.raises(ValueError, match="replay_starts must be in"):
        dataclasses.replace(task, replay_starts=1.5)
    with pytest.raises(ValueError, match="replay_start_distance must be positive"):
        dataclasses.replace(task, replay_start_distance=0.0)


@pytest.mark.slow
def test_a_replayed_episode_starts_in_a_state_its_member_stored():
    from agile_newton.env import MentorEnv
    from agile_newton.replay_starts import REPLAY_COLUMNS

    family = LeapFamily(knot_count=2, trigger_distance=(1.9, 1.9), knot_spacing=(0.05, 0.05), phase_sync=True)
    theta = np.zeros(family.dim)
    theta[-1] = 0.3
    gait = PMTGConfig(leg_offsets=(0.0, 0.0, 0.5, 0.5), gait=tuple(0.2 * np.sin(np.arange(GAIT_DIM))))
    pmtg = dataclasses.replace(gait, leap=LeapPrior(family=family, theta=tuple(theta)))
    task = dataclasses.replace(
        make_task("1"), replay_starts=1.0, replay_start_distance=1.99, episode_seconds=0.3
    )
    env = MentorEnv(4, population=2, task=task, seed=3, pmtg_config=pmtg)
    env.reset(seed=3)
    zero = torch.zeros(4, env.action_dim)
    for _ in range(30):  # the first episodes: each stores its state once, near x = 0.01
        _, _, _, truncated, _ = env.step(zero)
    assert truncated.all() and env.replay_bank.written.tolist() == [2, 2]
    rows = env.replay_bank.rows[:, :2]
    gap_start = env._gap_start
    for e in range(4):
        stored = rows[e // 2]
        q = env._q[e].clone()
        q[0] -= gap_start[e]
        match = (stored[:, REPLAY_COLUMNS["q"]] - q).abs().amax(dim=1) < 1e-5
        assert match.any(), e  # a state of its own member, moved onto this episode's gap
        row = stored[match][0]
        assert torch.equal(env._qd[e], row[REPLAY_COLUMNS["qd"]])
        assert env.episode_step[e] == round(float(row[REPLAY_COLUMNS["episode_step"]])) > 0
        assert env.pmtg.phase[e] == row[REPLAY_COLUMNS["phase"]]
        assert torch.equal(env.prev_action[e], row[REPLAY_COLUMNS["prev_action"]])
        assert torch.equal(env.leap.run_up_state()[e], row[REPLAY_COLUMNS["run_up"]])
        assert env.leap.trigger_step[e] == -1
    # the replayed episodes run on from their stored clocks, and store nothing again
    for _ in range(30 - int(env.episode_step.min())):
        env.step(zero)
    assert env.replay_bank.written.tolist() == [2, 2]
