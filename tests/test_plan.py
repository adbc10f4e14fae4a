"""The declared plan: steps in order, outputs passed on, repeats to a goal, skips and resumes."""

import json
import sys
from pathlib import Path

import pytest

from train import plan
from train.jump_tasks import EVALUATION_FRICTIONS, EVALUATION_NOISE, MOST_FLOOR_ROUNDS, MOST_ROUNDS, TASKS
from train.plan import Output, Repeat, Step

TOOL = str(Path(__file__).with_name("plan_tool.py"))


def _step(name, *args, **kw) -> Step:
    return Step(name=name, tool="plan_tool", args=("--out", "{out}", *args), **kw)


def _calls(run_dir: Path, name: str) -> list[dict]:
    return [json.loads(line) for line in (run_dir / name / "calls.txt").read_text().splitlines()]


@pytest.fixture(autouse=True)
def _tool_as_a_script(monkeypatch):
    """Run the stand-in tool as a script (``python -m plan_tool`` from the tests' folder)."""
    monkeypatch.setenv("PYTHONPATH", str(Path(TOOL).parent))


def test_steps_pass_outputs_on_repeat_to_their_goal_and_skip_when_finished(tmp_path):
    steps = [
        _step("a"),
        _step(
            "b", "--start", Output("a"), "--seed", "7", repeat=Repeat(rate="success_rate", goal=0.8, most=4)
        ),
        _step("c", "--start", Output("b")),
    ]
    record = plan.run_plan(steps, tmp_path, header={"task": "t"})
    # a 0.3; b 0.6, b_2 0.9 (the goal reached: no b_3); c from b's last run, 1.2
    assert list(record["steps"]) == ["a", "b", "b_2", "c"]
    assert record["steps"]["b_2"]["success_rate"] == pytest.approx(0.9)
    assert record["steps"]["c"]["success_rate"] == pytest.approx(1.2)
    assert record["steps"]["c"]["env_steps"] == 100
    second = _calls(tmp_path, "b_2")
    assert second == [{"resume": False, "seed": 8, "start": str(tmp_path / "b" / "best.json")}]
    assert _calls(tmp_path, "c")[0]["start"] == str(tmp_path / "b_2" / "best.json")
    assert json.loads((tmp_path / "plan.json").read_text())["steps"] == record["steps"]

    again = plan.run_plan(steps, tmp_path, header={"task": "t"})  # everything finished: nothing runs
    assert again["steps"] == record["steps"]
    assert len(_calls(tmp_path, "a")) == 1 and len(_calls(tmp_path, "c")) == 1
    with pytest.raises(RuntimeError, match="holds the run of"):
        plan.run_plan(steps, tmp_path, header={"task": "other"})


def test_a_check_after_each_repeat_decides_on_the_next_from_its_own_figures(tmp_path):
    check = _step("eval", "--start", Output("b"))  # the check of each run of b: its rate plus 0.3
    steps = [
        _step("a"),
        _step("b", "--start", Output("a"), repeat=Repeat(rate="success_rate", goal=1.0, most=4, check=check)),
        _step("c", "--start", Output("b")),
    ]
    record = plan.run_plan(steps, tmp_path)
    # a 0.3; b 0.6, checked 0.9 (under 1.0); b_2 0.9, checked 1.2: done, without a b_3
    assert list(record["steps"]) == ["a", "b", "b_eval", "b_2", "b_2_eval", "c"]
    assert record["steps"]["b_2_eval"]["success_rate"] == pytest.approx(1.2)
    assert _calls(tmp_path, "b_eval")[0]["start"] == str(tmp_path / "b" / "best.json")
    assert _calls(tmp_path, "b_2_eval")[0]["start"] == str(tmp_path / "b_2" / "best.json")
    assert _calls(tmp_path, "c")[0]["start"] == str(tmp_path / "b_2" / "best.json")  # not the check's
    assert plan.run_plan(steps, tmp_path)["steps"] == record["steps"]  # finished: nothing runs again


def test_a_checked_step_goes_on_from_its_best_run_and_hands_that_one_on(tmp_path):
    check = _step("eval", "--start", Output("b"))  # each run of b checked at its rate plus 0.3
    rates = '{"7": 0.6, "8": 0.2, "9": 0.4}'  # b, b_2, b_3 by their seeds: b_2 worse than b
    repeat = Repeat(rate="success_rate", goal=1.0, most=3, check=check)
    steps = [
        _step("a"),
        _step("b", "--start", Output("a"), "--seed", "7", "--seed-rates", rates, repeat=repeat),
        _step("c", "--start", Output("b")),
    ]
    record = plan.run_plan(steps, tmp_path)
    assert [record["steps"][n]["success_rate"] for n in ("b_eval", "b_2_eval", "b_3_eval")] == pytest.approx(
        [0.9, 0.5, 0.7]
    )
    assert _calls(tmp_path, "b_2_eval")[0]["start"] == str(tmp_path / "b_2" / "best.json")  # the new run
    assert _calls(tmp_path, "b_3")[0]["start"] == str(tmp_path / "b" / "best.json")  # from the best, not b_2
    assert _calls(tmp_path, "c")[0]["start"] == str(tmp_path / "b" / "best.json")


def test_a_checked_step_stops_after_its_patience_of_runs_that_climb_no_higher(tmp_path):
    check = _step("eval", "--start", Output("b"))  # each run of b checked at its rate plus 0.3
    rates = '{"7": 0.6, "8": 0.2, "9": 0.6, "10": 0.9}'  # b_3 only equals b; b_4 would reach the goal
    repeat = Repeat(rate="success_rate", goal=1.1, most=4, check=check, patience=2)
    steps = [
        _step("a"),
        _step("b", "--start", Output("a"), "--seed", "7", "--seed-rates", rates, repeat=repeat),
        _step("c", "--start", Output("b")),
    ]
    record = plan.run_plan(steps, tmp_path)
    assert list(record["steps"]) == ["a", "b", "b_eval", "b_2", "b_2_eval", "b_3", "b_3_eval", "c"]
    assert _calls(tmp_path, "c")[0]["start"] == str(tmp_path / "b" / "best.json")
    with pytest.raises(ValueError, match="patience needs a check"):
        Repeat(rate="success_rate", goal=1.0, most=3, patience=2)
    with pytest.raises(ValueError, match="patience needs a check"):
        Repeat(rate="success_rate", goal=1.0, most=3, check=check, patience=0)


@pytest.mark.parametrize(
    "cut, resumed", [("--fail-once", True), ("--fail-early", False)], ids=["saved", "unsaved"]
)
def test_a_failed_step_stops_the_plan_and_resumes_on_the_next_run_where_it_saved_its_state(
    tmp_path, cut, resumed
):
    steps = [_step("a"), _step("b", cut), _step("c")]
    with pytest.raises(RuntimeError, match="step b failed"):
        plan.run_plan(steps, tmp_path)
    assert not (tmp_path / "c").exists()
    record = plan.run_plan(steps, tmp_path)
    # cut before it saved a state (its folder there but empty of one), it runs again from the start
    assert [c["resume"] for c in _calls(tmp_path, "b")] == [False, resumed]
    assert list(record["steps"]) == ["a", "b", "c"] and len(_calls(tmp_path, "a")) == 1


def test_a_step_records_the_tools_own_wall_time_where_it_spans_more(tmp_path):
    """A resumed step's tool counts the runs before the cut; the plan's clock only this one."""
    record = plan.run_plan([_step("cut", "--wall", "5000"), _step("whole")], tmp_path)
    assert record["steps"]["cut"]["wall_s"] == 5000.0
    assert 0.001 < record["steps"]["whole"]["wall_s"] < 5000.0  # the plan's clock: the process' start


def test_a_plan_refuses_unknown_outputs_and_stop_points(tmp_path):
    with pytest.raises(ValueError, match="has not run before it"):
        plan.run_plan([_step("a", "--start", Output("b")), _step("b")], tmp_path)
    with pytest.raises(ValueError, match="no step 'x'"):
        plan.run_plan([_step("a")], tmp_path, stop_after="x")
    record = plan.run_plan([_step("a"), _step("b")], tmp_path / "run", stop_after="a")
    assert list(record["steps"]) == ["a"]


@pytest.mark.parametrize("name", sorted(TASKS))
def test_the_registered_plans_run_every_stage_over_their_last_search(name, capsys, tmp_path):
    steps = TASKS[name].plan(seed=5)
    names = [s.name for s in steps]
    assert names[0] == "gait" and names[-2:] == ["eval_program_friction_1.0_noise_0.03", "analysis"]
    assert names[names.index("stage_1") : names.index("eval") + 2] == [
        "stage_1", "stage_2", "stage_3", "eval", "eval_friction_0.4"
    ]  # fmt: skip
    assert len(set(names)) == len(names)
    by_name = {s.name: s for s in steps}
    assert Output("leap_floors") in by_name["stage_1"].args
    # what --resume continues from: a search's state, a stage's last.pt; an evaluation runs again
    assert {s.state for s in steps if s.tool.endswith("_search")} == {"search_state.json"}
    assert by_name["stage_3"].state == "last.pt" and by_name["eval"].state is None
    plan.run_plan(steps, tmp_path / "run", dry_run=True)  # resolves every output, writes nothing
    assert not (tmp_path / "run").exists()
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("python -m train.gait_search") and "--seed 5000" in lines[0]
    assert all(sys.executable not in line for line in lines)
    searches = [line.split() for line in lines if "_search " in line and "--evaluate" not in line]
    seeds = [words[words.index("--seed") + 1] for words in searches]
    assert len(set(seeds)) == len(seeds) == len(searches)  # every search, repeats too, at its own seed
    for step, most in (("leap_round", MOST_ROUNDS), ("leap_floors", MOST_FLOOR_ROUNDS)):  # checked each round
        checks = [line.split() for line in lines if "--evaluate" in line and f"/{step}" in line]
        assert len(checks) == most and len({words[words.index("--seed") + 1] for words in checks}) == 1
        runs = [step, *(f"{step}_{i}" for i in range(2, most + 1))]
        assert all(f"/{r}/best.json" in " ".join(check) for r, check in zip(runs, checks, strict=True))
    assert "--speed-feedback" in by_name["leap_floors"].args
    leaps = [s for s in TASKS[name].plan(seed=5, leap_algorithm="cma") if s.tool == "train.leap_search"]
    assert leaps and all(s.args[s.args.index("--algorithm") + 1] == "cma" for s in leaps)
    paid = [s for s in TASKS[name].plan(seed=5, flight_bonus=2.0) if s.tool == "train.leap_search"]
    assert paid and all(s.args[s.args.index("--flight-bonus") + 1] == "2" for s in paid)
    assert all("--flight-bonus" not in s.args for s in steps)  # the plan's own searches: no bonus
    with pytest.raises(ValueError, match="flight bonus"):
        TASKS[name].plan(seed=5, flight_bonus=-1.0)


def test_a_plan_over_a_given_program_trains_the_stages_and_the_baseline_at_their_env_steps():
    task = TASKS["gap"]
    steps = task.plan(seed=5, program=Path("given.json"), baseline=True)
    names = [s.name for s in steps]
    floors = ["", *(f"_friction_{mu:.1f}" for mu in EVALUATION_FRICTIONS)]
    conditions = [*floors, *(f"{f}_noise_{EVALUATION_NOISE:g}" for f in floors)]
    evaluations = [f"{p}{c}" for p in ("eval", "eval_baseline", "eval_program") for c in conditions]
    assert names == ["stage_1", "stage_2", "stage_3", "stage_baseline", *evaluations, "analysis"]
    by_name = {s.name: s for s in steps}
    for s in steps[:4]:
        assert s.args[s.args.index("--leap-program") + 1] == "given.json"
        assert "--randomization.friction" not in s.args
    assert "--program-alone" in by_name["eval_program_friction_1.0"].args
    both = by_name["eval_baseline_friction_1.0_noise_0.03"].args
    assert both[both.index("--friction") + 1] == "1.0" and both[both.index("--action-noise") + 1] == "0.03"
    assert "--program-alone" not in both
    floors = task.plan(seed=5, program=Path("given.json"), stage_friction=(0.4, 1.0))
    for s in floors[:3]:
        assert s.args[s.args.index("--randomization.friction") + 1 :][:2] == ("0.4", "1")
    noisier = task.plan(seed=5, program=Path("given.json"), baseline=True, action_std=0.03)
    for s in noisier[:4]:
        assert s.args[s.args.index("--ppo.init-noise-std") + 1] == "0.03"
    with pytest.raises(ValueError, match="PPO's"):
        task.plan(seed=5, algo="ars", action_std=0.03)

    def iterations(step: Step) -> int:
        return int(step.args[step.args.index("--iterations") + 1])

    assert iterations(by_name["stage_baseline"]) == sum(iterations(by_name[f"stage_{s}"]) for s in "123")
    assert "--ppo.policy-output-gain" in by_name["stage_baseline"].args  # from the program alone, as stage 1
    assert "baseline" in by_name["eval_baseline"].args


def test_a_stage_summary_reports_its_best_members_rates(tmp_path):
    path = tmp_path / "summary.json"
    path.write_text(json.dumps({"env_steps": 9, "best_member": 2, "eval_success_rate": [0.1, 0.2, 0.9, 0.4]}))
    assert plan.figures(path) == {"env_steps": 9, "eval_success_rate": 0.9}
    line = plan.table({"steps": {"stage_2": {**plan.figures(path), "wall_s": 60.0}}}).splitlines()[1]
    assert "eval_success 90%" in line


def test_the_stages_train_with_the_learner_asked_for_and_the_baseline_with_the_same_one():
    steps = TASKS["gap"].plan(seed=5, program=Path("given.json"), baseline=True, algo="ars")
    stages = [s for s in steps if s.tool == "train.stage"]
    assert [s.name for s in stages] == ["stage_1", "stage_2", "stage_3", "stage_baseline"]
    for s in stages:
        assert s.args[s.args.index("--algo") + 1] == "ars"
        assert not any(str(a).startswith("--ppo.") for a in s.args)
        # the batch is the members' perturbation pairs: 4 members x 2 x 16 directions
        assert int(s.args[s.args.index("--num-envs") + 1]) == 4 * 2 * 16
    ppo = [s for s in TASKS["gap"].plan(seed=5, program=Path("given.json")) if s.tool == "train.stage"]
    assert all("--algo" not in s.args for s in ppo)  # train.stage's default learner
    with pytest.raises(ValueError, match="learner"):
        TASKS["gap"].plan(seed=5, algo="sac")
