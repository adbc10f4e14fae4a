"""``--leap-program shipped``, the default of ``train.stage``: a new run trains over its course's
registered program, a stage that continues a run over the program that run records, and a stage
given ``--pmtg.*`` options or ``--init-from`` over none. Committed stages given their commands
again are still the same runs."""

import json
from pathlib import Path

import pytest
import tyro

from agile_newton.search.program_file import prior_config
from train import pipeline
from train.jump_tasks import TASKS
from train.stage_options import StageArgs, plain_options, with_leap_program
from train.stage_resume import finished_summary

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = {
    "gap": Path("results/score_success/search_0.9_success/best.json"),
    "hurdle": Path("results/hurdle_jump/search_closed_more2/best.json"),
}
"""The registered programs, those of results/paper's and results/paper_hurdle's stages."""
OTHER = Path("results/leap_gx/search_0.5_more/best.json")
"""Another committed program file."""


def _resolved(*argv: str) -> StageArgs:
    return with_leap_program(tyro.cli(StageArgs, args=list(argv)))


def _record(stage_dir: Path, recorded: dict) -> None:
    """A stage's ``config.json`` that records ``recorded`` as its options."""
    stage_dir.mkdir(parents=True)
    (stage_dir / "config.json").write_text(json.dumps({"stage": stage_dir.name[6:], "args": recorded}))


@pytest.mark.parametrize("course", ["gap", "hurdle"])
def test_a_new_run_trains_over_its_course_s_registered_program(tmp_path, monkeypatch, course):
    assert TASKS[course].course == course and TASKS[course].shipped_program == ROOT / SHIPPED[course]
    monkeypatch.chdir(ROOT)  # named as the results/ scripts name their programs
    args = _resolved("--course", course, "--run-dir", str(tmp_path))
    assert args.leap_program == SHIPPED[course]
    assert args.pmtg == prior_config(ROOT / SHIPPED[course]) and args.pmtg.leap.theta
    monkeypatch.chdir(tmp_path)  # outside the repository: the file itself, not the cwd's
    assert _resolved("--course", course, "--run-dir", str(tmp_path)).leap_program == ROOT / SHIPPED[course]


@pytest.mark.parametrize(
    "options",
    [["--pmtg.residual", "0.3"], ["--init-from", "elsewhere/stage_1/best.pt"], ["--leap-program", "None"]],
    ids=["pmtg-options", "init-from", "none"],
)
def test_pmtg_options_or_a_warm_start_train_over_no_program(tmp_path, options):
    args = _resolved(*options, "--run-dir", str(tmp_path))
    assert args.leap_program is None and not args.pmtg.leap.theta


@pytest.mark.parametrize(
    "recorded, expected",
    [({}, None), ({"leap_program": None}, None), ({"leap_program": str(OTHER)}, OTHER)],
    ids=["no-field", "none", "a-file"],
)
@pytest.mark.parametrize("stage", ["1", "2"])
def test_a_stage_that_continues_a_run_takes_the_program_it_records(tmp_path, monkeypatch, recorded, expected,
                                                                    stage):
    monkeypatch.chdir(ROOT)
    _record(tmp_path / "stage_1", recorded)  # stage 1's own record, or the one stage 2 starts from
    assert _resolved("--stage", stage, "--run-dir", str(tmp_path)).leap_program == expected


def test_a_stage_s_own_record_comes_before_the_previous_stage_s(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    _record(tmp_path / "stage_1", {"leap_program": str(OTHER)})
    _record(tmp_path / "stage_2", {"leap_program": None})
    assert _resolved("--stage", "2", "--run-dir", str(tmp_path)).leap_program is None
    assert _resolved("--stage", "3", "--run-dir", str(tmp_path)).leap_program is None


def test_the_pipeline_trains_over_the_plain_pmtg_unless_told(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    plain = with_leap_program(pipeline.PipelineArgs(run_dir=tmp_path))
    assert plain.leap_program is None and not pipeline.stage_args(plain, "2").pmtg.leap.theta
    shipped = with_leap_program(pipeline.PipelineArgs(run_dir=tmp_path, leap_program="shipped"))
    assert shipped.leap_program == SHIPPED["gap"]
    assert all(pipeline.stage_args(shipped, s).pmtg == shipped.pmtg for s in pipeline.STAGES)


@pytest.mark.parametrize("recorded", ["no-field", "none"])
def test_a_finished_plain_stage_of_before_is_still_finished(tmp_path, recorded):
    """A stage from before the default (plain PMTG, ``leap_program`` null or not recorded), given again."""
    options = plain_options(StageArgs(leap_program=None, run_dir=tmp_path))
    if recorded == "no-field":
        del options["leap_program"]
    _record(tmp_path / "stage_1", options)
    (tmp_path / "stage_1" / "summary.json").write_text(json.dumps({"stage": "1"}))
    given = _resolved("--run-dir", str(tmp_path))
    assert given.leap_program is None and finished_summary(given) == {"stage": "1"}


def test_committed_stages_over_a_program_are_still_finished(monkeypatch):
    """results/paper's stages, given the commands of their script (the program named by its file)."""
    monkeypatch.chdir(ROOT)
    common = [
        "--num-envs", "512", "--population", "4", "--eval-envs-per-member", "16",
        "--mentor-ranges.m1", "0.3", "0.7", "--mentor-ranges.m2", "0.25", "0.35",
        "--mentor-ranges.m3", "0.1", "0.3", "--mentor-ranges.m4", "0.0", "0.1",
        "--mentor-ranges.m5", "0.1", "0.15", "--search.ranking", "cleared",
        "--ppo.init-noise-std", "0.01", "--ppo.learning-rate", "1e-5", "--seed", "0",
        "--leap-program", str(SHIPPED["gap"]), "--course", "gap", "--gap-size", "0.9",
        "--run-dir", "results/paper",
    ]  # fmt: skip
    for stage, options in (("1", ["--iterations", "2", "--ppo.policy-output-gain", "0"]),
                           ("2", ["--iterations", "40"]), ("3", ["--iterations", "80"])):  # fmt: skip
        assert finished_summary(_resolved("--stage", stage, *common, *options)) is not None, stage
