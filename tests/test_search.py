"""Population-based mentor search: the exploit plan, and a stage-1 run that applies it."""

import csv

import numpy as np
import pytest
from short_task import short_task

from agile_newton.task import MentorRanges
from train import checkpoint, stage, stage_options
from train.search import SearchConfig, plan_exploits


def test_the_worst_take_a_perturbed_mentor_of_the_best_within_the_ranges():
    ranges = MentorRanges()
    mentors = ranges.sample(8, np.random.default_rng(0))
    returns = np.array([1.0, 5.0, np.nan, 3.0, 0.5, 4.0, 2.0, 6.0])
    plan = plan_exploits(
        returns, mentors, config=SearchConfig(kind="pbt"), ranges=ranges, seed=0, iteration=9
    )
    assert sorted(e.target for e in plan) == [2, 4]  # NaN (no finished episode) ranks last
    assert all(e.source in (7, 1) for e in plan)
    bounds = np.array([ranges.m1, ranges.m2, ranges.m3, ranges.m4, ranges.m5])
    for e in plan:
        assert ((e.mentor >= bounds[:, 0]) & (e.mentor <= bounds[:, 1])).all()
        assert not np.allclose(e.mentor, mentors[e.source])
    again = plan_exploits(
        returns, mentors, config=SearchConfig(kind="pbt"), ranges=ranges, seed=0, iteration=9
    )
    assert all(np.array_equal(a.mentor, b.mentor) for a, b in zip(plan, again, strict=True))
    assert (
        plan_exploits(
            returns[:1], mentors[:1], config=SearchConfig(kind="pbt"), ranges=ranges, seed=0, iteration=9
        )
        == []
    )


def test_pbt_stage_copies_the_best_policy_into_the_worst_member(tmp_path, monkeypatch):
    monkeypatch.setattr(stage_options, "make_task", short_task)
    stage.main(
        [
            "--stage",
            "1",
            "--num-envs",
            "8",
            "--population",
            "4",
            "--iterations",
            "3",
            "--search.kind",
            "pbt",
            "--search.interval",
            "2",
            "--ppo.num-steps-per-env",
            "8",
            "--ppo.num-learning-epochs",
            "1",
            "--ppo.num-mini-batches",
            "1",
            "--eval-envs-per-member",
            "1",
            "--run-dir",
            str(tmp_path),
        ]
    )
    out = tmp_path / "stage_1"
    with (out / "pbt.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 1 and rows[0]["iteration"] == "1"  # after 2 iterations, not at the end
    target, source = int(rows[0]["target"]), int(rows[0]["source"])
    saved = checkpoint.load(out / "last.pt")
    np.testing.assert_allclose(
        saved["mentors"][target], [float(rows[0][f"m{i}"]) for i in range(1, 6)], rtol=1e-6
    )
    assert not np.allclose(saved["mentors"][target], saved["mentors"][source])
    steps = saved["trainer"]["optimizer"]["steps"]  # the copy restarted the target's optimiser
    assert steps[target] == 1 and steps[source] == 3


def test_pbt_is_refused_outside_stage_1(tmp_path, capsys):
    with pytest.raises(SystemExit):
        stage.main(["--stage", "baseline", "--search.kind", "pbt", "--run-dir", str(tmp_path)])
    assert "pbt" in capsys.readouterr().err
