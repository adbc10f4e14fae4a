"""Per-member random streams, member-first states, and a population split over two workers."""

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from short_task import short_task

from agile_newton.errors import OptionError
from agile_newton.learn import concat_member_states, slice_member_state
from agile_newton.seeding import MemberStreams, member_seed
from train import checkpoint, stage, stage_options
from train.plot import read_metrics
from train.worker import check_ray_address, split_members, start_local_ray

TIMING = ("iteration_s", "update_s")
ROOT = Path(__file__).resolve().parents[1]


def test_a_member_draws_the_same_whatever_its_block():
    whole = MemberStreams(7, range(4), purpose="course", device="cpu")
    tail = MemberStreams(7, range(2, 4), purpose="course", device="cpu")
    assert torch.equal(whole.rand(5)[2:], tail.rand(5))
    assert torch.equal(whole.randn(3, 2)[2:], tail.randn(3, 2))


def test_streams_differ_by_member_purpose_and_seed():
    seeds = {member_seed(0, 0, "a"), member_seed(0, 1, "a"), member_seed(0, 0, "b"), member_seed(1, 0, "a")}
    assert len(seeds) == 4


def test_stream_state_round_trips():
    streams = MemberStreams(3, range(2), purpose="ppo", device="cpu")
    state = streams.get_state()
    first = streams.rand(4)
    streams.set_state(state)
    assert torch.equal(streams.rand(4), first)
    with pytest.raises(ValueError, match="streams"):
        streams.set_state(state[:1])


def test_split_members_covers_the_population_in_order():
    assert split_members(5, 2) == [range(0, 2), range(2, 5)]
    assert [len(r) for r in split_members(4, 4)] == [1, 1, 1, 1]
    with pytest.raises(ValueError, match="workers"):
        split_members(2, 3)


def test_member_states_concatenate_and_slice_back():
    state = {"a": torch.arange(6.0).view(3, 2), "b": [torch.arange(3), {"c": torch.zeros(3, 1)}], "n": 5}
    parts = [slice_member_state(state, r) for r in (range(0, 1), range(1, 3))]
    joined = concat_member_states(parts)
    assert torch.equal(joined["a"], state["a"]) and torch.equal(joined["b"][0], state["b"][0])
    assert joined["n"] == 5



def _run(tmp_path, monkeypatch, workers: int):
    monkeypatch.setattr(stage_options, "make_task", short_task)
    run_dir = tmp_path / f"workers_{workers}"
    stage.main(
        ["--stage", "1", "--num-envs", "8", "--population", "4", "--iterations", "3",
         "--workers", str(workers), "--ppo.num-steps-per-env", "8", "--ppo.num-learning-epochs", "1",
         "--ppo.num-mini-batches", "1", "--eval-envs-per-member", "2", "--run-dir", str(run_dir)]
    )
    return run_dir / "stage_1"


@pytest.mark.slow
def test_two_workers_train_the_members_as_one_does(tmp_path, monkeypatch):
    one, two = _run(tmp_path, monkeypatch, 1), _run(tmp_path, monkeypatch, 2)
    a, b = read_metrics(one / "metrics.csv").columns, read_metrics(two / "metrics.csv").columns
    assert a.keys() == b.keys()
    for key in a:
        if key in TIMING:
            continue
        np.testing.assert_allclose(a[key], b[key], rtol=1e-4, atol=1e-5, err_msg=key)
    assert np.isfinite(a["train_return"]).any()  # episodes of 5 steps finished, so returns were compared
    best_a, best_b = (torch.load(d / "best.pt", weights_only=False) for d in (one, two))
    assert best_a["member"] == best_b["member"]
    np.testing.assert_allclose(best_a["mentor"], best_b["mentor"])
    last_a, last_b = (checkpoint.load(d / "last.pt") for d in (one, two))
    for key, value in last_a["trainer"]["actor_critic"].items():
        torch.testing.assert_close(value, last_b["trainer"]["actor_critic"][key], rtol=1e-4, atol=1e-5)
    summary_a = (one / "summary.json").read_text()
    assert '"workers": 1' in summary_a and '"workers": 2' in (two / "summary.json").read_text()


@pytest.mark.slow
def test_resume_with_another_worker_count_continues_the_same_run(tmp_path, monkeypatch):
    """A checkpoint holds the whole population's state, however many workers wrote it."""
    run_dir = _run(tmp_path, monkeypatch, 2)
    assert len(list(run_dir.glob("last.*.member*.pt"))) == 4  # beside last.pt, one file per member
    saved = checkpoint.load(run_dir / "last.pt")
    assert saved["trainer"]["streams"].shape[0] == 4
    assert all(v.shape[0] == 4 for v in saved["trainer"]["actor_critic"].values())
    stage.main(
        ["--stage", "1", "--num-envs", "8", "--population", "4", "--iterations", "4", "--workers", "1",
         "--ppo.num-steps-per-env", "8", "--ppo.num-learning-epochs", "1", "--ppo.num-mini-batches", "1",
         "--eval-envs-per-member", "2", "--run-dir", str(run_dir.parent), "--resume"]
    )
    c = read_metrics(run_dir / "metrics.csv").columns
    assert sorted(set(c["iteration"].tolist())) == [0, 1, 2, 3, 4]
    assert not math.isnan(float(c["eval_return"][-1]))


def test_more_workers_than_members_is_one_error_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        stage.main(["--num-envs", "4", "--population", "2", "--workers", "3", "--run-dir", str(tmp_path)])
    assert exit_info.value.code == 2
    assert "--workers" in capsys.readouterr().err


def test_local_ray_workers_keep_the_priority_of_the_run():
    import os

    import ray

    start_local_ray(1)
    try:
        niceness = ray.get(ray.remote(lambda: os.nice(0)).remote())
    finally:
        ray.shutdown()
    assert niceness == os.nice(0)  # Ray's default would be 15 more


@pytest.mark.parametrize("address, match", [
    ("head", "is not HOST:PORT"),
    ("127.0.0.1:70000", "is not HOST:PORT"),
    ("127.0.0.1:1", "no Ray cluster answers at 127.0.0.1:1"),
    ("ray://127.0.0.1:1", "no Ray cluster answers at 127.0.0.1:1"),
])
def test_a_ray_address_that_cannot_work_is_an_option_error(address, match):
    with pytest.raises(OptionError, match=f"--ray-address .*{match}"):
        check_ray_address(address)


def test_a_ray_address_where_nothing_answers_is_one_error_line_at_once(tmp_path):
    """Not minutes of Ray's connection retries: one line, before anything is built or written."""
    argv = ["--stage", "1", "--num-envs", "8", "--workers", "2", "--ray-address", "127.0.0.1:1",
            "--run-dir", str(tmp_path / "run")]
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "train.stage", *argv], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    elapsed = time.perf_counter() - start
    lines = done.stderr.splitlines()
    errors = [line for line in lines if line.startswith("error:")]
    assert done.returncode == 2 and len(errors) == 1, done.stderr
    assert "--ray-address 127.0.0.1:1" in errors[0]
    assert not any("gcs" in line.lower() or "retry" in line.lower() for line in lines), done.stderr
    assert elapsed < 30
    assert not (tmp_path / "run").exists()
