"""Learning-curve plots of a run directory: synthetic metrics, stage offsets, bad input."""

import csv
import math

import numpy as np
import pytest

from train import plot

FIELDS = ("iteration", "env_steps", "member", "train_return", "train_success", "eval_return", "eval_success",
          "progress")
HEADER = ",".join(FIELDS) + "\n"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def write_stage(run_dir, stage, *, population, iterations, steps_per_iteration, eval_every=0, start=0.0):
    """A metrics.csv as the stage CLI writes it; member p's return is ``start + iteration + p``."""
    out = run_dir / f"stage_{stage}"
    out.mkdir(parents=True)
    nan = math.nan
    with (out / "metrics.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        writer.writeheader()
        for it in range(iterations + 1):
            final = it == iterations
            evaluated = final or (eval_every and (it + 1) % eval_every == 0 and it + 1 < iterations)
            for p in range(population):
                value = start + it + p
                writer.writerow({
                    "iteration": it,
                    "env_steps": min(it + 1, iterations) * steps_per_iteration,
                    "member": p,
                    # no episode ends in the first iteration: NaN, as the stage writes it
                    "train_return": nan if final or it == 0 else value,
                    "train_success": nan if final or it == 0 else 0.5,
                    "eval_return": value if evaluated else nan,
                    "eval_success": 1.0 if evaluated else nan,
                    "progress": min(it / iterations, 1.0),
                })


@pytest.fixture
def run_dir(tmp_path):
    write_stage(tmp_path, "1", population=4, iterations=6, steps_per_iteration=4 * 96, eval_every=2)
    write_stage(tmp_path, "2", population=2, iterations=3, steps_per_iteration=2 * 96, start=5.0)
    write_stage(tmp_path, "3", population=2, iterations=3, steps_per_iteration=2 * 96, start=8.0)
    write_stage(tmp_path, "baseline", population=2, iterations=12, steps_per_iteration=2 * 96, eval_every=4)
    return tmp_path


def test_plots_are_written(run_dir, capsys):
    plot.main([str(run_dir)])
    printed = capsys.readouterr().out.split()
    expected = [run_dir / "plots" / "returns.png", run_dir / "plots" / "success.png"]
    assert printed == [str(p) for p in expected]
    for path in expected:
        data = path.read_bytes()
        assert data.startswith(PNG_SIGNATURE) and len(data) > 10_000


def test_out_directory(run_dir, tmp_path):
    paths = plot.plot_run(run_dir, tmp_path / "figures")
    assert [p.name for p in paths] == ["returns.png", "success.png"]
    assert all(p.parent == tmp_path / "figures" and p.stat().st_size > 0 for p in paths)


def test_stages_follow_each_other_on_the_x_axis(run_dir):
    stages = plot.read_run(run_dir)
    assert stages["1"].population == 4 and stages["1"].env_steps_per_member == 6 * 96
    train = stages["1"].curve("train_return")
    # iteration 0 has no finished episode; iteration i has env steps (i + 1) x 96 per member
    np.testing.assert_array_equal(train.steps, 96.0 * np.arange(2, 7))
    np.testing.assert_array_equal(train.mean, np.arange(1, 6) + 1.5)
    np.testing.assert_array_equal(train.low, np.arange(1, 6))
    np.testing.assert_array_equal(train.high, np.arange(1, 6) + 3)
    # evaluations every 2 iterations plus the final one
    np.testing.assert_array_equal(stages["1"].curve("eval_return").steps, 96.0 * np.array([2, 4, 6]))
    stage2 = stages["2"].curve("eval_return", offset=stages["1"].env_steps_per_member)
    np.testing.assert_array_equal(stage2.steps, [6 * 96 + 3 * 96])


def test_a_metric_no_member_measured_gives_an_empty_curve(run_dir):
    metrics = plot.read_run(run_dir)["2"]
    assert metrics.curve("train_success").steps.size == 2
    columns = {**metrics.columns, "eval_success": np.full_like(metrics.columns["eval_success"], np.nan)}
    assert plot.StageMetrics(columns=columns, population=2).curve("eval_success").steps.size == 0


@pytest.mark.parametrize(
    "content",
    [None, "", HEADER, "iteration,member\n0,0\n", HEADER + ",".join(["x"] * len(FIELDS)) + "\n"],
    ids=["empty-dir", "empty-file", "no-rows", "missing-columns", "not-a-number"],
)
def test_bad_run_dir_is_one_error_line(tmp_path, capsys, content):
    if content is not None:
        (tmp_path / "stage_1").mkdir()
        (tmp_path / "stage_1" / "metrics.csv").write_text(content)
    with pytest.raises(SystemExit) as exc:
        plot.main([str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
    assert not (tmp_path / "plots").exists()


def test_metrics_of_older_versions_are_read_under_the_names_of_now():
    from pathlib import Path

    old = Path(__file__).resolve().parents[1] / "results" / "ab_running_start" / "control" / "metrics.csv"
    assert "checkpoint_rate" in old.read_text().splitlines()[0]  # written before the rename
    metrics = plot.read_metrics(old)
    assert "mentor_target_rate" in metrics.columns and "checkpoint_rate" not in metrics.columns
    assert np.isfinite(metrics.columns["mentor_target_rate"]).any()


def test_the_seeds_figure_bands_the_seeds_population_means(run_dir, tmp_path):
    other = tmp_path / "seed1"
    write_stage(other, "1", population=4, iterations=6, steps_per_iteration=4 * 96, eval_every=2, start=10.0)
    write_stage(other, "baseline", population=2, iterations=12, steps_per_iteration=2 * 96, eval_every=4)
    runs = [plot.read_run(run_dir), plot.read_run(other)]
    first, second = (run["1"].curve("train_return") for run in runs)
    curve = plot.seed_curve([first, second])
    # members 0-3 of seed 0 return it + p (mean it + 1.5), of seed 1 10 + it + p (mean 11.5 + it)
    assert np.array_equal(curve.steps, first.steps)
    assert curve.low == pytest.approx(first.mean) and curve.high == pytest.approx(second.mean)
    assert curve.mean == pytest.approx(first.mean + 5.0)
    assert plot.seed_curve([]).steps.size == 0
    plot.main([str(run_dir), "--replicates", str(other), "--out", str(tmp_path / "figs")])
    for name in ("seeds_returns.png", "seeds_success.png"):
        assert (tmp_path / "figs" / name).read_bytes().startswith(PNG_SIGNATURE)
