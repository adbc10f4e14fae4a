"""The gap curriculum of levels that follow each env's success."""

import dataclasses

import numpy as np
import pytest
import torch

from agile_newton.env import MentorEnv
from agile_newton.task import GapLevels, final_task, make_task


def test_levels_span_low_to_high():
    levels = GapLevels(low=0.1, high=0.9, step=0.05)
    assert levels.count == 17
    assert levels.value(0) == pytest.approx(0.1) and levels.value(16) == pytest.approx(0.9)
    assert torch.allclose(levels.value(torch.tensor([0.0, 8.0, 30.0])), torch.tensor([0.1, 0.5, 0.9]))
    with pytest.raises(ValueError):
        GapLevels(low=0.5, high=0.3)


def test_the_final_task_of_levels_is_the_top_gap():
    task = dataclasses.replace(make_task("1"), gap_curriculum="levels", gap_levels=GapLevels(high=0.8))
    final = final_task(task)
    assert final.gap_curriculum == "linear"
    assert final.curriculum_at(0.0)["gap_size_low"] == final.curriculum_at(1.0)["gap_size_high"] == 0.8


def test_an_env_moves_up_when_it_clears_down_when_it_falls_short_and_past_the_top_to_a_random_level():
    task = dataclasses.replace(make_task("1"), gap_curriculum="levels")
    env = MentorEnv(6, task=task, seed=0)
    env.reset(seed=0)
    levels = task.gap_levels
    assert torch.equal(env.gap_level, torch.zeros(6, dtype=torch.int64))
    assert torch.allclose(env._gap_size, torch.full((6,), levels.low))
    top = levels.count - 1
    env.gap_level = torch.tensor([3, 3, 3, 0, top, 5])
    env.statistics.max_x = torch.tensor([9.0, 2.1, 1.0, 1.0, 9.0, 9.0])  # at the gap but for envs 2 and 3
    done = torch.tensor([True, True, True, True, True, False])
    cleared = torch.tensor([True, False, False, False, True, True])
    fell_into_gap = torch.tensor([False, True, False, False, False, False])
    env._move_gap_levels(done, cleared, fell_into_gap)
    assert env.gap_level.tolist() == [4, 2, 2, 0, top + 1, 5]
    env._mask.copy_(done)
    env._reset_masked()
    assert 0 <= int(env.gap_level[4]) < levels.count
    expected = [levels.value(float(k)) for k in env.gap_level[:5].tolist()]
    assert torch.allclose(env._gap_size[:5], torch.tensor(expected))
    assert float(env._gap_size[5]) == pytest.approx(levels.low)  # not done: its course stays as it was


def test_start_levels_move_the_gap_away_and_keep_the_stages_gap_size():
    levels = GapLevels(low=2.0, step=0.25, quantity="start")
    task = dataclasses.replace(make_task("2"), gap_curriculum="levels", gap_levels=levels)
    assert task.gap_levels.high == pytest.approx(3.0)  # the stage's last gap start
    assert task.gap_levels.count == 5
    env = MentorEnv(4, task=task, seed=0)
    env.reset(seed=0)
    assert torch.allclose(env._gap_start, torch.full((4,), 2.0))
    assert torch.allclose(env._gap_size, torch.full((4,), 0.9))
    env.gap_level = torch.tensor([1, 2, 3, 4])
    env._mask.fill_(True)
    env._reset_masked()
    assert torch.allclose(env._gap_start, torch.tensor([2.25, 2.5, 2.75, 3.0]))
    assert torch.allclose(env._gap_size, torch.full((4,), 0.9))
    beyond_edge = env.mentor_target()[:, 0] - env._gap_start  # the mentor follows the gap
    assert torch.allclose(beyond_edge, beyond_edge[0].expand(4))
    stats = env.episode_statistics()
    assert stats["level_gap_p50"][0] == pytest.approx(2.625)
    # the evaluation draws the stage's final starts, U(2, 3) m, whatever level the envs reached
    final = final_task(task).curriculum_at(0.0)
    assert (final["gap_start_low"], final["gap_start_high"]) == (2.0, 3.0)
    with pytest.raises(ValueError, match="does not end on the"):
        dataclasses.replace(task, gap_levels=GapLevels(low=2.0, high=5.5, quantity="start"))


def test_levels_that_demote_only_on_a_fall_into_the_gap_keep_an_env_that_stopped_short():
    levels = GapLevels(demote="fell_in")
    task = dataclasses.replace(make_task("1"), gap_curriculum="levels", gap_levels=levels)
    env = MentorEnv(3, task=task, seed=0)
    env.reset(seed=0)
    env.gap_level = torch.tensor([3, 3, 3])
    env.statistics.max_x = torch.tensor([1.0, 2.1, 9.0])  # env 0 never reached the gap
    done = torch.tensor([True, True, True])
    env._move_gap_levels(done, torch.tensor([False, False, True]), torch.tensor([False, True, False]))
    assert env.gap_level.tolist() == [3, 2, 4]


def test_episode_statistics_report_the_mean_gap_and_the_largest_cleared():
    env = MentorEnv(2, task=make_task("1"), seed=0)
    env.reset(seed=0)
    env._gap_size.copy_(torch.tensor([0.4, 0.7]))
    done, cleared = torch.tensor([True, True]), torch.tensor([True, False])
    env.statistics.tally(done, cleared, torch.zeros(2), env.collected)
    stats = env.episode_statistics()
    assert stats["gap_size_mean"][0] == pytest.approx(0.55) and stats["cleared_size_max"][0] == pytest.approx(
        0.4
    )


def test_episode_statistics_report_the_distribution_of_the_levels():
    levels = GapLevels(low=0.1, step=0.1)  # up to the task's final 0.9 m: levels 0..8
    task = dataclasses.replace(make_task("1"), gap_curriculum="levels", gap_levels=levels)
    env = MentorEnv(10, population=2, task=task, seed=0)
    env.reset(seed=0)
    env.gap_level = torch.tensor([0, 0, 0, 0, 8, 2, 2, 2, 2, 9])  # the last one goes to a random level
    stats = env.episode_statistics()
    assert stats["level_gap_p50"] == pytest.approx([0.1, 0.3])
    # linear between the sorted sizes: 0.6 of the way from the 4th to the 5th of five
    assert stats["level_gap_p90"] == pytest.approx([0.1 + 0.6 * 0.8, 0.3 + 0.6 * 0.6])
    plain = MentorEnv(2, task=make_task("1"), seed=0)
    plain.reset(seed=0)
    assert np.isnan(plain.episode_statistics()["level_gap_p10"]).all()


@pytest.mark.slow
def test_a_stage_trains_on_levels_and_keeps_the_member_that_clears(tmp_path):
    import json

    from train import stage

    stage.main(
        [
            "--stage",
            "1",
            "--num-envs",
            "4",
            "--population",
            "2",
            "--iterations",
            "1",
            "--ppo.num-steps-per-env",
            "4",
            "--ppo.num-learning-epochs",
            "1",
            "--ppo.num-mini-batches",
            "1",
            "--eval-envs-per-member",
            "1",
            "--gap-curriculum",
            "levels",
            "--search.ranking",
            "cleared",
            "--run-dir",
            str(tmp_path),
        ]
    )
    out = tmp_path / "stage_1"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ranking"] == "cleared" and len(summary["eval_cleared_gap_rate"]) == 2
    config = json.loads((out / "config.json").read_text())
    assert config["args"]["gap_curriculum"] == "levels" and config["task"]["gap_levels"]["step"] == 0.05


@pytest.mark.slow
def test_the_levels_are_part_of_the_training_state_and_a_resume_goes_on_from_them(tmp_path, monkeypatch):
    from short_task import short_task

    from train import checkpoint, stage, stage_options
    from train.worker import MemberWorker

    monkeypatch.setattr(stage_options, "make_task", short_task)
    argv = ["--stage", "1", "--num-envs", "6", "--population", "2", "--ppo.num-steps-per-env", "4",
            "--ppo.num-learning-epochs", "1", "--ppo.num-mini-batches", "1", "--eval-envs-per-member", "1",
            "--gap-curriculum", "levels", "--run-dir", str(tmp_path)]
    stage.main([*argv, "--iterations", "1"])
    last = tmp_path / "stage_1" / "last.pt"
    state = checkpoint.load(last)
    assert tuple(state["gap_levels"].shape) == (2, 3)
    state["gap_levels"] = torch.tensor([[0, 1, 2], [3, 4, 5]])
    checkpoint.save(state, last, per_member="trainer", population=2)
    started = []
    original = MemberWorker.start

    def start(self, seed):
        started.append(self.env.gap_level.clone())
        original(self, seed)

    monkeypatch.setattr(MemberWorker, "start", start)
    stage.main([*argv, "--iterations", "2", "--resume"])
    assert torch.equal(started[0], torch.arange(6))
