"""Stage and pipeline CLIs: stages 1 -> 2 -> 3 -> baseline, warm starts, resume, bad input.

Episodes are shortened to 5 policy steps (the stages' ``make_task`` is patched) so that the
evaluations after each stage stay cheap; everything else runs as on the command line.
"""

import json
import os
import shutil
import signal
from pathlib import Path

import pytest
import torch
import tyro
from short_task import short_task

from agile_newton.learn import runner
from agile_newton.learn.ppo import PPO, PPOConfig
from agile_newton.task import PhysicsRandomization, final_task
from train import checkpoint, pipeline, stage, stage_options
from train.jump_tasks import TASKS
from train.plot import read_metrics

EPISODE_S = 0.05
TINY_PPO = ["--ppo.num-steps-per-env", "4", "--ppo.num-learning-epochs", "1", "--ppo.num-mini-batches", "1",
            "--eval-envs-per-member", "1"]
PIPELINE = ["smoke", "--envs-per-member", "2", "--population", "2", "2", "2", "--iterations", "1", "1", "2",
            "--baseline", "--baseline-population", "2", *TINY_PPO]
STAGE_FILES = ("config.json", "metrics.csv", "last.pt", "best.pt", "summary.json")



def _clone(state):
    if isinstance(state, torch.Tensor):
        return state.clone()
    if isinstance(state, dict):
        return {key: _clone(value) for key, value in state.items()}
    if isinstance(state, (list, tuple)):
        return type(state)(_clone(value) for value in state)
    return state


class RolloutSpy:
    """Wraps :func:`~agile_newton.learn.runner.ppo_rollout`: keeps each trainer's state at its first
    rollout, can interrupt one (with Ctrl-C's ``KeyboardInterrupt``, or with a SIGTERM to this process)."""

    def __init__(self, monkeypatch, *, interrupt_at: int | None = None, sigterm: bool = False):
        self.calls = 0
        self.trainers: list[PPO] = []
        self.first_states: list[dict] = []
        self.interrupt_at = interrupt_at
        original = runner.ppo_rollout

        def rollout(trainer, env, obs):
            self.calls += 1
            if self.calls == self.interrupt_at:
                if sigterm:
                    os.kill(os.getpid(), signal.SIGTERM)  # its handler raises in this thread, now
                    raise AssertionError("the SIGTERM did not interrupt the run")
                raise KeyboardInterrupt
            if not any(t is trainer for t in self.trainers):
                self.trainers.append(trainer)
                self.first_states.append(_clone(trainer.state_dict()))
            return original(trainer, env, obs)

        monkeypatch.setattr(runner, "ppo_rollout", rollout)


def _assert_equal_states(a, b):
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)


def _member(state: dict, p: int) -> dict:
    return {key: value[p] for key, value in state.items()}


def _leftovers(run_dir: Path) -> list[Path]:
    return sorted(run_dir.rglob("*.tmp"))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A pipeline run interrupted in stage 3's second iteration, then resumed to the end."""
    run_dir = tmp_path_factory.mktemp("pipeline")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(stage_options, "make_task", short_task)
        interrupted = RolloutSpy(mp, interrupt_at=4)  # rollouts: stage 1, stage 2, stage 3 (twice)
        with pytest.raises(SystemExit) as exc:  # Ctrl-C: a hint to resume, exit 130
            pipeline.main([*PIPELINE, "--run-dir", str(run_dir)])
        assert exc.value.code == 130
        checkpoint_at_interrupt = checkpoint.load(run_dir / "stage_3" / "last.pt")
        stage_files_at_interrupt = sorted(p.name for p in (run_dir / "stage_3").iterdir())
        kept_mtimes = {s: (run_dir / f"stage_{s}" / "summary.json").stat().st_mtime_ns for s in ("1", "2")}
        resumed = RolloutSpy(mp)
        pipeline.main([*PIPELINE, "--run-dir", str(run_dir), "--resume"])
    return {"dir": run_dir, "interrupted": interrupted, "resumed": resumed, "kept_mtimes": kept_mtimes,
            "checkpoint_at_interrupt": checkpoint_at_interrupt,
            "stage_files_at_interrupt": stage_files_at_interrupt}


@pytest.mark.slow
def test_pipeline_writes_every_stage(run):
    run_dir = run["dir"]
    summaries = json.loads((run_dir / "summary.json").read_text())
    assert list(summaries) == ["1", "2", "3", "baseline"]
    for name, iterations in (("1", 1), ("2", 1), ("3", 2)):
        out = run_dir / f"stage_{name}"
        assert all((out / f).is_file() for f in STAGE_FILES), name
        summary = json.loads((out / "summary.json").read_text())
        assert summary == summaries[name]
        assert summary["population"] == 2 and summary["num_envs"] == 4 and summary["iterations"] == iterations
        assert summary["env_steps"] == iterations * 4 * 4
    # stages 2 and 3 keep the best mentor of the stage before
    assert summaries["2"]["best_mentor"] == summaries["1"]["best_mentor"]
    assert summaries["3"]["best_mentor"] == summaries["2"]["best_mentor"]
    assert not _leftovers(run_dir)


@pytest.mark.slow
def test_baseline_gets_the_stages_env_steps_per_member(run):
    summaries = json.loads((run["dir"] / "summary.json").read_text())
    per_member = sum(summaries[s]["env_steps"] / summaries[s]["population"] for s in ("1", "2", "3"))
    baseline = summaries["baseline"]
    assert per_member == 32  # 4 iterations of 4 steps x 2 envs
    assert baseline["iterations"] == 4
    assert baseline["env_steps"] / baseline["population"] == per_member
    stages = [summaries[s] for s in ("1", "2", "3")]
    assert pipeline.baseline_iterations(stages, steps_per_iteration=10) == 4  # rounded up


@pytest.mark.slow
def test_every_member_starts_from_the_previous_best(run):
    run_dir = run["dir"]
    first = run["interrupted"].first_states  # trainers of stages 1, 2, 3 in creation order
    own_std = torch.tensor(PPOConfig().init_noise_std).log()
    for previous, state in (("1", first[1]), ("2", first[2])):
        best = torch.load(run_dir / f"stage_{previous}" / "best.pt", weights_only=False)
        expected = dict(best["policy"]["actor_critic"])
        assert not torch.allclose(expected["log_std"], own_std)  # trained away from its start
        expected["log_std"] = own_std.expand_as(expected["log_std"])  # each stage's own noise
        for p in range(2):
            _assert_equal_states(_member(state["actor_critic"], p), expected)
            _assert_equal_states(_member(state["normalizer"], p), best["policy"]["normalizer"])
    # stage 1 starts from scratch: its members are initialised independently
    stage1 = first[0]["actor_critic"]
    assert any(not torch.equal(v[0], v[1]) for v in stage1.values() if v.dim() > 1)


@pytest.mark.slow
def test_resume_keeps_finished_stages_and_continues_the_interrupted_one(run):
    run_dir = run["dir"]
    assert "last.pt" in run["stage_files_at_interrupt"] and "best.pt" not in run["stage_files_at_interrupt"]
    assert run["checkpoint_at_interrupt"]["iteration"] == 1
    for s, mtime in run["kept_mtimes"].items():
        assert (run_dir / f"stage_{s}" / "summary.json").stat().st_mtime_ns == mtime
    resumed = run["resumed"]
    # stage 3 continues (one iteration left), then the baseline trains its 4: nothing else runs
    assert resumed.calls == 1 + 4 and len(resumed.trainers) == 2
    _assert_equal_states(resumed.first_states[0]["actor_critic"],
                         run["checkpoint_at_interrupt"]["trainer"]["actor_critic"])
    c = read_metrics(run_dir / "stage_3" / "metrics.csv").columns
    for member in (0, 1):
        rows = c["member"] == member
        assert c["iteration"][rows].tolist() == [0, 1, 2]
        assert c["env_steps"][rows].tolist() == [16, 32, 32]


@pytest.mark.slow
@pytest.mark.parametrize("sigterm", [False, True], ids=["ctrl-c", "sigterm"])
def test_stage_resume_after_interruption(tmp_path, monkeypatch, sigterm):
    monkeypatch.setattr(stage_options, "make_task", short_task)
    argv = ["--stage", "1", "--num-envs", "4", "--population", "2", "--iterations", "2", *TINY_PPO,
            "--run-dir", str(tmp_path)]
    RolloutSpy(monkeypatch, interrupt_at=2, sigterm=sigterm)
    with pytest.raises(SystemExit) as exc:
        stage.main(argv)
    assert exc.value.code == 130
    saved = checkpoint.load(tmp_path / "stage_1" / "last.pt")
    assert saved["iteration"] == 1 and saved["env_steps"] == 16
    spy = RolloutSpy(monkeypatch)
    stage.main([*argv, "--resume"])
    assert spy.calls == 1
    _assert_equal_states(spy.first_states[0]["actor_critic"], saved["trainer"]["actor_critic"])
    assert torch.equal(spy.first_states[0]["optimizer"]["lr"], saved["trainer"]["optimizer"]["lr"])
    c = read_metrics(tmp_path / "stage_1" / "metrics.csv").columns
    assert sorted(c["iteration"].tolist()) == [0, 0, 1, 1, 2, 2]
    assert c["env_steps"][c["iteration"] == 1].tolist() == [32, 32]
    assert not _leftovers(tmp_path)


def _checkpoints(run_dir: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in sorted(run_dir.rglob("*.pt"))}


@pytest.mark.parametrize(
    "argv, garbage_checkpoint",
    [
        (["--num-envs", "0"], False),
        (["--num-envs", "5", "--population", "2"], False),
        (["--stage", "2"], False),
        (["--resume"], True),
        (["--replay-starts", "1.5"], False),
        (["--replay-start-distance", "-1"], False),
    ],
    ids=["zero-envs", "population-does-not-divide", "stage-2-without-stage-1", "corrupt-checkpoint",
         "replay-fraction", "replay-distance"],
)
def test_stage_bad_input_is_one_error_line(tmp_path, capsys, argv, garbage_checkpoint):
    if garbage_checkpoint:
        (tmp_path / "stage_1").mkdir()
        (tmp_path / "stage_1" / "last.pt").write_bytes(b"not a checkpoint")
    before = _checkpoints(tmp_path)
    with pytest.raises(SystemExit) as exc:
        stage.main([*argv, "--run-dir", str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
    assert _checkpoints(tmp_path) == before
    assert not _leftovers(tmp_path)


@pytest.mark.parametrize(
    "options",
    [["--envs-per-member", "0"], ["--population", "2", "0", "2"], ["--algo", "ars"]],
    ids=["zero-envs", "zero-population", "ars-envs"],
)
def test_pipeline_bad_input_is_one_error_line(tmp_path, capsys, options):
    with pytest.raises(SystemExit) as exc:
        pipeline.main(["smoke", *options, "--run-dir", str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
def test_pipeline_refuses_a_used_run_dir_without_resume(run, tmp_path, capsys):
    run_dir = tmp_path / "copy"
    shutil.copytree(run["dir"], run_dir)
    before = _checkpoints(run_dir)
    with pytest.raises(SystemExit) as exc:
        pipeline.main([*PIPELINE, "--run-dir", str(run_dir)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--resume" in err[0]
    assert _checkpoints(run_dir) == before


# --leap-program ----------------------------------------------------------------------------------
ROOT = Path(__file__).resolve().parents[1]
PROGRAM = ROOT / "results" / "leap_gx" / "search_0.5_more" / "best.json"
"""A committed leap program file (``train.leap_search``'s ``best.json``) that the tests copy."""
ONE_ITERATION = ["--stage", "1", "--num-envs", "4", "--population", "2", "--iterations", "1", *TINY_PPO,
                 "--gap-size", "0.5"]


def _program(path: Path, edit=None) -> Path:
    """A copy of :data:`PROGRAM` at ``path``, changed by ``edit(data)`` first."""
    data = json.loads(PROGRAM.read_text())
    if edit is not None:
        edit(data)
    path.write_text(json.dumps(data))
    return path


def _nan_theta(data):
    data["leap"]["theta"][0] = float("nan")


def _nan_frequency(data):
    data["pmtg"]["frequency"] = [float("nan"), 4.5]


@pytest.mark.parametrize("cli", ["stage", "pipeline"])
@pytest.mark.parametrize(
    "content",
    [None, "not json", "[1, 2]", '{"pmtg": {"leg_offsets": [0, 0, 0, 0], "gait": []}}', _nan_theta,
     _nan_frequency],
    ids=["missing", "not-json", "not-a-program", "no-leap", "nan-theta", "nan-frequency"],
)
def test_a_bad_leap_program_is_one_error_line(tmp_path, capsys, cli, content):
    path = tmp_path / "program.json"
    if callable(content):
        _program(path, content)
    elif content is not None:
        path.write_text(content)
    run_dir = tmp_path / "run"
    argv = ONE_ITERATION if cli == "stage" else ["smoke", *TINY_PPO]
    with pytest.raises(SystemExit) as exc:
        (stage if cli == "stage" else pipeline).main(
            [*argv, "--leap-program", str(path), "--run-dir", str(run_dir)]
        )
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --leap-program"), err
    assert not run_dir.exists()


def test_a_leap_program_with_other_pmtg_options_is_refused(tmp_path, capsys):
    argv = [*ONE_ITERATION, "--leap-program", str(PROGRAM), "--pmtg.residual", "0.1",
            "--run-dir", str(tmp_path)]
    with pytest.raises(SystemExit) as exc:
        stage.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--pmtg" in err[0]
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
def test_a_stage_trains_over_a_leap_program_and_resumes_only_over_it(tmp_path, capsys, monkeypatch):
    from agile_newton.env import MentorEnv
    from agile_newton.search.program_file import prior_config

    monkeypatch.setattr(stage_options, "make_task", short_task)
    built = []
    original = MentorEnv.__init__

    def spy(self, *args, **kwargs):
        built.append(kwargs["pmtg_config"])
        original(self, *args, **kwargs)

    monkeypatch.setattr(MentorEnv, "__init__", spy)
    program = _program(tmp_path / "program.json")
    run_dir = tmp_path / "run"
    argv = [*ONE_ITERATION, "--leap-program", str(program), "--run-dir", str(run_dir)]
    stage.main(argv)
    theta = tuple(json.loads(program.read_text())["leap"]["theta"])
    assert built and all(c == prior_config(program) and c.leap.theta == theta for c in built)
    config = json.loads((run_dir / "stage_1" / "config.json").read_text())["args"]
    assert config["leap_program"] == str(program) and tuple(config["pmtg"]["leap"]["theta"]) == theta
    assert tuple(checkpoint.load(run_dir / "stage_1" / "best.pt")["pmtg"]["leap"]["theta"]) == theta

    def nudge(data):
        data["leap"]["theta"][0] *= 0.5

    other = _program(tmp_path / "other.json", nudge)
    files = {p: p.read_bytes() for p in (run_dir / "stage_1").iterdir()}
    capsys.readouterr()
    for given in (["--leap-program", str(other)], ["--leap-program", "None"]):  # another program, or none
        with pytest.raises(SystemExit) as exc:
            stage.main([*ONE_ITERATION, *given, "--iterations", "2", "--resume", "--run-dir", str(run_dir)])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: --leap-program"), err
    assert {p: p.read_bytes() for p in (run_dir / "stage_1").iterdir()} == files


@pytest.mark.slow
def test_a_finished_stage_run_again_says_so_in_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(stage_options, "make_task", short_task)
    argv = [*ONE_ITERATION, "--run-dir", str(tmp_path)]
    stage.main(argv)
    out = tmp_path / "stage_1"
    last = capsys.readouterr().out.strip().splitlines()[-1]  # the best member's evaluation
    assert last == stage.result_line(json.loads((out / "summary.json").read_text()), episodes=1, where=out)
    assert "cleared rate" in last and "success rate" in last
    recorded = json.loads((out / "config.json").read_text())["args"]["leap_program"]  # the default's file
    assert Path(recorded).resolve() == TASKS["gap"].shipped_program
    files = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    for again in ([], ["--resume"], ["--workers", "2"]):  # the same run, resumed, or on more workers
        capsys.readouterr()
        stage.main([*argv, *again])
        captured = capsys.readouterr()
        assert captured.out.strip().splitlines() == [
            f"stage 1 already finished: results in {out} (summary.json); nothing to do"
        ]
        assert not captured.err.strip()
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == files
    with pytest.raises(SystemExit) as exc:  # other options are refused, naming one
        stage.main([*argv, "--seed", "1"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--seed 1 differs" in err[0]
    with pytest.raises(SystemExit) as exc:  # more iterations need --resume
        stage.main([*argv, "--iterations", "2"])
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--resume" in err[0]


@pytest.mark.slow
def test_the_baseline_trains_with_ars_too(tmp_path, monkeypatch):
    monkeypatch.setattr(stage_options, "make_task", short_task)
    ars = ["--algo", "ars", "--population", "2", "--ars.num-directions", "1", "--ars.num-top-directions", "1",
           "--num-envs", "4", "--iterations", "2", "--eval-envs-per-member", "1"]  # fmt: skip
    stage.main(["--stage", "baseline", *ars, "--run-dir", str(tmp_path)])
    summary = json.loads((tmp_path / "stage_baseline" / "summary.json").read_text())
    assert summary["algo"] == "ars" and summary["iterations"] == 2 and summary["env_steps"] > 0
    assert checkpoint.load(tmp_path / "stage_baseline" / "best.pt")["algo"] == "ars"


def test_the_training_floors_are_an_option_and_the_evaluations_keep_the_simulations():
    args = tyro.cli(stage_options.StageArgs, args=["--stage", "2", "--randomization.friction", "0.4", "1.0"])
    task = stage_options.stage_task(args)
    assert task.randomization.friction == (0.4, 1.0) and task.randomization.trunk_mass is None
    assert final_task(task).randomization == PhysicsRandomization()
    plain = stage_options.stage_task(tyro.cli(stage_options.StageArgs, args=[]))
    assert plain.randomization == PhysicsRandomization()
