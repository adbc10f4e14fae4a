"""Tasks that make sense: every gap a task draws fits its course, and every tool refuses the same ones.

Also the final gap of a run (``--gap-size``): stage 1's curriculum ends at it, the later stages hold
it, and a stage refuses a previous stage trained for another.
"""

import dataclasses
import json

import pytest
from test_eval import write_checkpoint

from agile_newton.task import GapLevels, check_task, final_task, make_task
from train import eval as eval_tool
from train import pipeline, stage
from train.evaluation_task import evaluation_task


@pytest.mark.parametrize("size, match", [
    (-0.5, "gap size -0.5 m: must be positive"),
    (0.0, "gap size 0 m: must be positive"),
    (5.0, "does not end on the 6 m course"),
    (float("nan"), "must be finite"),
])
def test_a_gap_that_does_not_fit_the_course_is_refused_where_the_task_is_built(size, match):
    for s in ("1", "2", "3", "baseline"):
        with pytest.raises(ValueError, match=match):
            make_task(s, gap_size=size)


def test_every_gap_a_task_draws_must_end_on_the_course():
    make_task("3", gap_size=3.0)  # g_x up to 3 m: the far edge at the course's end
    with pytest.raises(ValueError, match="a gap from 3 m to 6.1 m does not end on the 6 m course"):
        make_task("3", gap_size=3.1)
    make_task("1", gap_size=3.9)  # stage 1 holds its gap at 2 m
    with pytest.raises(ValueError, match="gap start 0.2 m: must be at least 0.5 m"):
        evaluation_task("1", "gap", gap_start=0.2)


def test_hurdle_and_level_options_are_checked_too():
    with pytest.raises(ValueError, match="wider than its 0.1 m hurdle"):
        make_task("1", "hurdle", gap_size=0.08)
    with pytest.raises(ValueError, match="gap levels start at 0.6 m, above their top 0.5 m"):
        dataclasses.replace(make_task("1", gap_size=0.5), gap_curriculum="levels",
                            gap_levels=GapLevels(low=0.6))
    task = make_task("1")
    check_task(task)
    with pytest.raises(ValueError, match="dropout"):
        dataclasses.replace(task, dropout=dataclasses.replace(task.dropout, end=1.5))


def test_the_final_gap_sets_every_stage_and_the_top_of_the_levels():
    s1 = make_task("1", gap_size=0.5)
    assert (s1.gap_size.low, s1.gap_size.high.end) == (0.3, 0.5)
    assert make_task("1", gap_size=0.2).gap_size.low == 0.2
    levels = dataclasses.replace(s1, gap_curriculum="levels")
    assert levels.gap_levels.high == 0.5 and final_task(levels).gap_size.low == 0.5
    for s in ("2", "3", "baseline"):
        task = make_task(s, gap_size=0.5)
        assert task.gap_size.low == task.gap_size.high.end == final_task(task).gap_size.low == 0.5
    assert make_task("3").gap_size.low == 0.9 and make_task("3", "hurdle").gap_size.low == 0.45


def _one_error_line(capsys, call) -> str:
    with pytest.raises(SystemExit) as exc:
        call()
    assert exc.value.code == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


@pytest.mark.parametrize("size", ["-0.5", "5"])
def test_every_tool_refuses_a_gap_off_the_course_with_one_line(tmp_path, capsys, size):
    best = write_checkpoint(tmp_path / "best.pt")
    line = _one_error_line(capsys, lambda: eval_tool.main(["--checkpoint", str(best), "--gap-size", size]))
    assert f"--gap-size {float(size):g}" in line
    run = tmp_path / "run"
    line = _one_error_line(capsys, lambda: stage.main(["--gap-size", size, "--run-dir", str(run)]))
    assert f"--gap-size {float(size):g}" in line
    smoke = ["smoke", "--gap-size", size, "--run-dir", str(run)]
    line = _one_error_line(capsys, lambda: pipeline.main(smoke))
    assert f"--gap-size {float(size):g}" in line
    assert not run.exists()


def test_a_top_level_apart_from_the_final_gap_is_refused(tmp_path, capsys):
    argv = ["--gap-curriculum", "levels", "--gap-levels.high", "0.5", "--run-dir", str(tmp_path)]
    line = _one_error_line(capsys, lambda: stage.main(argv))
    assert "--gap-size" in line


def test_a_stage_refuses_a_previous_stage_trained_for_another_gap(tmp_path, capsys):
    previous = tmp_path / "stage_1"
    previous.mkdir()
    (previous / "best.pt").write_bytes(b"not read: the gap is checked first")
    task = dataclasses.asdict(dataclasses.replace(make_task("1"), gap_curriculum="levels"))
    (previous / "config.json").write_text(json.dumps({"task": task}))
    line = _one_error_line(
        capsys, lambda: stage.main(["--stage", "2", "--gap-size", "0.5", "--run-dir", str(tmp_path)])
    )
    assert "trained for a final gap of 0.9 m, not --gap-size 0.5" in line
