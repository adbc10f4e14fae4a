"""The learner's figures in metrics.csv, in learning.png and in TensorBoard event files; older
metrics.csv files without them."""

import math
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from short_task import short_task

from train import plot, stage, stage_metrics, stage_options
from train.worker import LEARNING_METRICS

ROOT = Path(__file__).resolve().parents[1]
PPO_ONLY = ("noise_std",)
"""Learner columns PPO leaves NaN (ARS's)."""
TINY = ["--num-envs", "4", "--population", "2", "--iterations", "1", "--ppo.num-steps-per-env", "4",
        "--ppo.num-learning-epochs", "1", "--ppo.num-mini-batches", "1", "--eval-envs-per-member", "1"]



@pytest.fixture(scope="module")
def tensorboard_run(tmp_path_factory):
    """A one-iteration PPO stage 1 with ``--logger tensorboard``."""
    pytest.importorskip("tensorboard")
    run_dir = tmp_path_factory.mktemp("tensorboard_run")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(stage_options, "make_task", short_task)
        stage.main([*TINY, "--logger", "tensorboard", "--run-dir", str(run_dir)])
    return run_dir


@pytest.mark.slow
def test_ppo_writes_the_learner_columns(tensorboard_run):
    c = plot.read_metrics(tensorboard_run / "stage_1" / "metrics.csv").columns
    trained = c["iteration"] == 0
    for name in LEARNING_METRICS:
        values = c[name][trained]
        assert values.shape == (2,)
        assert np.isnan(values).all() if name in PPO_ONLY else np.isfinite(values).all(), name
        assert np.isnan(c[name][~trained]).all(), name  # the final evaluation row has none
    assert (c["learning_rate"][trained] > 0).all() and (c["action_std_tg"][trained] > 0).all()


@pytest.mark.slow
def test_plot_draws_the_learner_figure(tensorboard_run, tmp_path):
    paths = plot.plot_run(tensorboard_run, tmp_path)
    names = [p.name for p in paths]  # one iteration of short episodes ends none: no diagnostics
    assert names[:2] == ["returns.png", "success.png"] and names[-1] == "learning.png"
    assert (tmp_path / "learning.png").stat().st_size > 10_000


@pytest.mark.slow
def test_tensorboard_gets_every_column_per_member(tensorboard_run):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = list((tensorboard_run / "stage_1" / "tensorboard").glob("events.out.tfevents.*"))
    assert len(events) == 1
    log = EventAccumulator(str(events[0]))
    log.Reload()
    tags = set(log.Tags()["scalars"])
    names = ("kl", "value_loss", "action_std_residual")
    assert {f"{name}/member_{p}" for name in names for p in (0, 1)} <= tags
    assert "noise_std/member_0" not in tags  # NaN values are left out
    c = plot.read_metrics(tensorboard_run / "stage_1" / "metrics.csv").columns
    (kl,) = log.Scalars("kl/member_1")
    assert kl.step == 0 and kl.value == pytest.approx(c["kl"][(c["member"] == 1) & (c["iteration"] == 0)][0])


def test_a_missing_tensorboard_is_one_error_line_before_training(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "tensorboard", None)  # as if it were not installed
    with pytest.raises(SystemExit) as exc:
        stage.main([*TINY, "--logger", "tensorboard", "--run-dir", str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --logger tensorboard needs the tensorboard package")
    assert not any(tmp_path.iterdir())


def test_learner_panels_cover_the_learner_columns():
    assert {name for name, _, _ in plot.LEARNING} == set(LEARNING_METRICS)


def test_a_committed_run_without_the_columns_still_plots_and_resumes(tmp_path):
    run_dir = tmp_path / "gap_cpu"
    shutil.copytree(ROOT / "results" / "gap_cpu", run_dir, ignore=shutil.ignore_patterns("analysis", "plots"))
    old = run_dir / "stage_1" / "metrics.csv"
    assert "kl" not in old.read_text().splitlines()[0]
    assert [p.name for p in plot.plot_run(run_dir, tmp_path / "plots")] == ["returns.png", "success.png"]
    # what a resume does to the log: drop the rows past the checkpoint, gain the columns, go on
    rows_before = plot.read_metrics(old).columns["iteration"]
    kept = int(rows_before.max())
    stage_metrics.truncate_log(old, kept, stage_metrics.METRIC_FIELDS)
    row = {"iteration": kept, "env_steps": 1, "member": 0, "train_return": 1.0, "train_success": 0.0,
           "eval_return": math.nan, "eval_success": math.nan, "progress": 0.5,
           **{name: 0.25 for name in LEARNING_METRICS}}
    stage_metrics.write_metrics(old, [row])
    c = plot.read_metrics(old).columns
    assert c["iteration"].size == int((rows_before < kept).sum()) + 1
    assert np.isnan(c["kl"][:-1]).all() and c["kl"][-1] == 0.25
    assert "learning.png" in [p.name for p in plot.plot_run(run_dir, tmp_path / "again")]


@pytest.mark.slow
def test_ars_writes_its_step_size_and_noise_and_nan_for_the_rest(tmp_path, monkeypatch):
    monkeypatch.setattr(stage_options, "make_task", short_task)
    stage.main(["--algo", "ars", "--num-envs", "4", "--population", "2", "--iterations", "1",
                "--ars.num-directions", "1", "--ars.num-top-directions", "1", "--ars.step-size", "0.03",
                "--ars.noise-std", "0.02", "--eval-envs-per-member", "1", "--run-dir", str(tmp_path)])
    c = plot.read_metrics(tmp_path / "stage_1" / "metrics.csv").columns
    trained = c["iteration"] == 0
    assert c["learning_rate"][trained].tolist() == pytest.approx([0.03, 0.03])
    assert c["noise_std"][trained].tolist() == pytest.approx([0.02, 0.02])
    for name in set(LEARNING_METRICS) - {"learning_rate", "noise_std"}:
        assert np.isnan(c[name]).all(), name
