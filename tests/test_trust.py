"""What a new user can get wrong, or what can go wrong under them: non-finite checkpoints, failed
exports and writes, resumes with other options, bad hyperparameters, and replaying a policy under
the env it was trained in, by the code it names. Unsafe checkpoint files: ``test_checkpoint.py``.

Stage runs are tiny (4 envs, 4-step rollouts, 5-step episodes) as in ``test_stage.py``.
"""

import csv
import dataclasses
import json
import re

import numpy as np
import pytest
import torch
from short_task import short_task

import agile_newton.env
from agile_newton.contact import ContactMaterial
from agile_newton.env import ACTION_DIM, OBS_DIM, OBS_LAYOUT, MentorEnv
from agile_newton.learn import runner
from agile_newton.learn.ppo import PPO, PPOConfig
from agile_newton.pmtg import PMTGConfig
from agile_newton.search.program_file import prior_config
from agile_newton.sim import SimConfig
from agile_newton.task import make_task
from train import checkpoint, export_onnx, export_usd, provenance, stage, stage_metrics, stage_options
from train import eval as evaluation
from train.jump_tasks import TASKS
from train.stage_result import load_checkpoint

SMALL = PPOConfig(proprio_hidden_dims=(32,), policy_hidden_dims=(32,), value_hidden_dims=(32,))
TINY = ["--stage", "1", "--num-envs", "4", "--population", "2", "--ppo.num-steps-per-env", "4",
        "--ppo.num-learning-epochs", "1", "--ppo.num-mini-batches", "1", "--eval-envs-per-member", "1"]


@pytest.fixture
def short(monkeypatch):
    """Stage tasks with 5-step episodes."""
    monkeypatch.setattr(stage_options, "make_task", short_task)


def write_result(path, *, sim=SimConfig(), pmtg=PMTGConfig(), nan=False, **extra):
    """An untrained PPO stage result, as ``python -m train.stage`` writes it."""
    ppo = PPO(OBS_LAYOUT, OBS_DIM, ACTION_DIM, 1, 1, config=SMALL, device="cpu", seed=0)
    policy = ppo.member_state_dict(0)
    if nan:
        policy["actor_critic"]["policy.layers.0.weight"][0, 0] = float("nan")
    data = {"algo": "ppo", "stage": "1", "course": "gap", "member": 0, "policy": policy,
            "mentor": [0.5, 0.0, 0.1, 0.0, 0.3], "config": dataclasses.asdict(SMALL),
            "sim": dataclasses.asdict(sim), "pmtg": dataclasses.asdict(pmtg), "eval_return": 0.0, **extra}
    checkpoint.save({k: v for k, v in data.items() if v is not None}, path)
    return path


def without_progress(err: str) -> list[str]:
    """The non-blank lines of ``err`` that are not a progress bar's (tqdm draws ``NN%|``)."""
    return [line for line in err.splitlines() if line.strip() and "%|" not in line]


def error_line(capsys) -> str:
    """The one ``error:`` line on stderr, its last line (after any progress bar)."""
    err = without_progress(capsys.readouterr().err)
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def expect_exit(code, main, argv):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == code


def no_simulation(monkeypatch, *modules):
    """Make building an env fail the test: errors must come before any simulation."""

    def refuse(*args, **kwargs):
        raise AssertionError("an env was built")

    monkeypatch.setattr(agile_newton.env.MentorEnv, "__init__", refuse)
    for module in modules:
        monkeypatch.setattr(module, "WorkerGroup", refuse)


# 2 -----------------------------------------------------------------------------------------------
def test_env_counts_nonfinite_actions():
    env = MentorEnv(2, task=make_task("1"))
    env.reset(seed=0)
    actions = torch.zeros(2, ACTION_DIM)
    actions[0, 3] = float("nan")
    info = env.step(actions)[4]
    assert info["nonfinite_action"].tolist() == [True, False]


def test_evaluation_counts_nonfinite_actions(tmp_path, monkeypatch):
    path = write_result(tmp_path / "best.pt")
    def nan_actions(self, obs):
        return torch.full((len(obs), ACTION_DIM), np.nan)

    monkeypatch.setattr(PPO, "act_deterministic", nan_actions)
    args = evaluation.EvalArgs(checkpoint=path, episodes=2, num_envs=2, episode_seconds=0.03)
    result = evaluation.evaluate(args)
    assert result["nonfinite_action_steps"] == 6 and result["nonfinite_action_episodes"] == 2
    assert "6 steps in 2 episodes" in evaluation.format_table(result)


@pytest.mark.parametrize("tool", ["eval", "onnx", "usd"])
def test_nonfinite_policy_is_refused(tmp_path, capsys, monkeypatch, tool):
    path = write_result(tmp_path / "best.pt", nan=True)
    no_simulation(monkeypatch)
    main, extra = {"eval": (evaluation.main, ["--episodes", "1"]), "onnx": (export_onnx.main, []),
                   "usd": (export_usd.main, ["--out", str(tmp_path / "e.usda")])}[tool]
    expect_exit(2, main, ["--checkpoint", str(path), *extra])
    assert "non-finite" in error_line(capsys)
    assert not (tmp_path / "policy.onnx").exists() and not (tmp_path / "e.usda").exists()


@pytest.mark.slow
def test_resume_from_nonfinite_checkpoint_is_refused(tmp_path, capsys, short):
    argv = [*TINY, "--iterations", "1", "--run-dir", str(tmp_path)]
    stage.main(argv)
    last = tmp_path / "stage_1" / "last.pt"
    state = checkpoint.load(last)
    state["trainer"]["actor_critic"]["log_std"][1, 0] = float("inf")
    checkpoint.save(state, last)
    capsys.readouterr()
    expect_exit(2, stage.main, [*TINY, "--iterations", "2", "--run-dir", str(tmp_path), "--resume"])
    assert "non-finite" in error_line(capsys)


@pytest.mark.slow
@pytest.mark.parametrize("what", ["parameters", "loss"])
def test_training_stops_when_nonfinite_and_keeps_the_last_good_checkpoint(tmp_path, capsys, monkeypatch,
                                                                         short, what):
    original, calls = PPO.update, []

    def update(self):
        result = original(self)
        calls.append(1)
        if len(calls) == 2:  # the second iteration goes bad
            if what == "parameters":
                with torch.no_grad():
                    self.actor_critic.log_std[1, 0] = float("nan")
            else:
                self.last_update["value_loss"][1] = float("nan")
        return result

    monkeypatch.setattr(PPO, "update", update)
    expect_exit(2, stage.main, [*TINY, "--iterations", "3", "--run-dir", str(tmp_path)])
    line = error_line(capsys)
    assert f"non-finite {what} of member(s) [1] in iteration 2" in line and "keeps the 1 before" in line
    out = tmp_path / "stage_1"
    saved = checkpoint.load(out / "last.pt")
    assert saved["iteration"] == 1 and not checkpoint.nonfinite_entries(saved["trainer"])
    rows = (out / "metrics.csv").read_text().strip().splitlines()[1:]
    assert len(rows) == 2 and all(r.startswith("0,") for r in rows)
    assert not (out / "best.pt").exists()


# 3 -----------------------------------------------------------------------------------------------
def test_failed_onnx_export_keeps_the_old_file(tmp_path, capsys, monkeypatch):
    import onnxruntime

    path = write_result(tmp_path / "best.pt")
    out = tmp_path / "policy.onnx"
    out.write_bytes(b"a good export")

    class Wrong(onnxruntime.InferenceSession):
        def run(self, names, feeds):
            return [a + 1.0 for a in super().run(names, feeds)]

    monkeypatch.setattr(onnxruntime, "InferenceSession", Wrong)
    expect_exit(2, export_onnx.main, ["--checkpoint", str(path)])
    assert "differ" in error_line(capsys)
    assert out.read_bytes() == b"a good export"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["best.pt", "policy.onnx"]


# 4 -----------------------------------------------------------------------------------------------
def test_eval_prints_the_table_before_a_failed_json_write(tmp_path, capsys, monkeypatch):
    path = write_result(tmp_path / "best.pt")

    def fail(obj, path):
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr(checkpoint, "save_json", fail)
    argv = ["--checkpoint", str(path), "--episodes", "1", "--episode-seconds", "0.02"]
    expect_exit(2, evaluation.main, [*argv, "--json", str(tmp_path / "eval.json")])
    captured = capsys.readouterr()
    assert "mean return" in captured.out
    assert re.search(r"^commit +unknown \(not recorded\)$", captured.out, re.M)  # an older result
    err = without_progress(captured.err)
    assert len(err) == 1 and err[0].startswith("error: ") and "eval.json" in err[0]


def test_unwritable_outputs_are_one_error_before_any_simulation(tmp_path, capsys, monkeypatch):
    # running as root ignores directory permissions: a path under a regular file is unwritable for anyone
    blocked = tmp_path / "a_file"
    blocked.write_text("")
    path = write_result(tmp_path / "best.pt")
    no_simulation(monkeypatch, stage)
    expect_exit(2, evaluation.main, ["--checkpoint", str(path), "--json", str(blocked / "eval.json")])
    assert "cannot write" in error_line(capsys)
    expect_exit(2, export_usd.main, ["--checkpoint", str(path), "--out", str(blocked / "episode.usda")])
    assert "cannot write" in error_line(capsys)
    expect_exit(2, stage.main, [*TINY, "--run-dir", str(blocked / "run")])
    assert "cannot write" in error_line(capsys)


# 5 -----------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_resume_refuses_other_options_and_may_only_extend_iterations(tmp_path, capsys, short):
    argv = [*TINY, "--run-dir", str(tmp_path)]
    stage.main([*argv, "--iterations", "2"])
    out = tmp_path / "stage_1"
    files = {p.name: p.read_bytes() for p in out.iterdir()}  # last.pt and its member files among them
    capsys.readouterr()
    expect_exit(2, stage.main, [*argv, "--iterations", "2", "--resume", "--num-envs", "8"])
    assert "--num-envs" in error_line(capsys)
    expect_exit(2, stage.main, [*argv, "--iterations", "2", "--resume", "--ppo.clip-param", "0.3"])
    assert "--ppo.clip-param" in error_line(capsys)
    expect_exit(2, stage.main, [*argv, "--iterations", "1", "--resume"])
    assert "--iterations 1" in error_line(capsys)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == files
    stage.main([*argv, "--iterations", "3", "--resume"])  # extending is fine
    assert json.loads((out / "summary.json").read_text())["iterations"] == 3
    assert json.loads((out / "config.json").read_text())["args"]["iterations"] == 3


# 6 -----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("option, value", [
    ("--ppo.num-mini-batches", "0"),
    ("--ppo.num-steps-per-env", "0"),
    ("--ppo.init-noise-std", "0"),
    ("--ppo.init-noise-std", "0.3 0.1"),  # neither one value nor one per action (15)
    ("--ppo.init-noise-std", "0.3 -0.1"),
    ("--ppo.gamma", "1.5"),
    ("--ppo.num-mini-batches", "100"),  # more than the 4 x 2 samples of a member
    ("--ars.num-top-directions", "0"),
    ("--training-episode-seconds", "0"),
])
def test_hyperparameters_are_checked_up_front(tmp_path, capsys, monkeypatch, option, value):
    no_simulation(monkeypatch, stage)
    expect_exit(2, stage.main, [*TINY, option, *value.split(), "--run-dir", str(tmp_path)])
    line = error_line(capsys)
    assert option in line and "math domain" not in line
    assert not any(tmp_path.iterdir())


def test_an_internal_error_is_not_reported_as_bad_input(tmp_path, monkeypatch):
    def bug(*args, **kwargs):
        raise ValueError("an internal bug")

    monkeypatch.setattr(stage, "WorkerGroup", bug)
    with pytest.raises(ValueError, match="an internal bug"):
        stage.main([*TINY, "--run-dir", str(tmp_path)])


# 7 -----------------------------------------------------------------------------------------------
def test_replay_uses_the_saved_env_config(tmp_path, monkeypatch):
    sim = SimConfig(robot_contact=ContactMaterial(mu=0.8), robot_inertia="urdf")
    pmtg = PMTGConfig(frequency=(2.0, 5.0))
    path = write_result(tmp_path / "best.pt", sim=sim, pmtg=pmtg)
    policy = load_checkpoint(path)
    assert policy.sim == sim and policy.pmtg == pmtg
    built = []
    original = MentorEnv.__init__

    def spy(self, *args, **kwargs):
        built.append((kwargs["sim_config"], kwargs["pmtg_config"]))
        original(self, *args, **kwargs)

    monkeypatch.setattr(MentorEnv, "__init__", spy)
    evaluation.evaluate(evaluation.EvalArgs(checkpoint=path, episodes=1, num_envs=1, episode_seconds=0.02))
    assert built == [(sim, pmtg)]


@pytest.mark.parametrize("change, match", [
    (lambda d: d.pop("sim"), "does not record"),
    (lambda d: d.pop("pmtg"), "does not record"),
    (lambda d: d["pmtg"].update(stride_shape="bound"), "unknown fields \\['stride_shape'\\]"),
    (lambda d: d["sim"].pop("contact_gap"), "missing fields \\['contact_gap'\\]"),
    (lambda d: d["sim"].update(robot_inertia="cad"), "cannot honour 'cad'"),
    (lambda d: d["sim"]["robot_contact"].update(mu=-1.0), "cannot honour"),
])
def test_checkpoint_env_config_this_code_cannot_honour_is_refused(tmp_path, change, match):
    path = write_result(tmp_path / "best.pt")
    data = checkpoint.load(path)
    change(data)
    checkpoint.save(data, path)
    with pytest.raises(checkpoint.CheckpointError, match=match):
        load_checkpoint(path)


@pytest.mark.slow
def test_stage_files_record_the_env_config(tmp_path, short):
    stage.main([*TINY, "--iterations", "1", "--run-dir", str(tmp_path), "--sim.contact-gap", "0.02"])
    out = tmp_path / "stage_1"
    policy = load_checkpoint(tmp_path)
    shipped = prior_config(TASKS["gap"].shipped_program)  # the default --leap-program's settings
    assert policy.sim == SimConfig(contact_gap=0.02) and policy.pmtg == shipped
    assert json.loads((out / "config.json").read_text())["args"]["sim"]["contact_gap"] == 0.02
    assert checkpoint.load(out / "last.pt")["args"]["sim"]["contact_gap"] == 0.02
    # ... and the code that wrote them
    code = json.loads((out / "config.json").read_text())["code"]
    assert checkpoint.load(out / "last.pt")["code"] == code == checkpoint.load(out / "best.pt")["code"]
    assert set(code) == {"commit", "dirty", "diff_sha256"}
    if (provenance.PROJECT_ROOT / ".git").exists():  # the tests run in a checkout
        assert re.fullmatch(r"[0-9a-f]{40}", code["commit"]) and isinstance(code["dirty"], bool)


def test_ctrl_c_prints_a_resume_hint(tmp_path, capsys, monkeypatch, short):
    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "ppo_rollout", interrupt)
    argv = [*TINY, "--run-dir", str(tmp_path)]
    expect_exit(130, stage.main, argv)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == (
        "interrupted; resume with: python -m train.stage " + " ".join(argv) + " --resume"
    )


@pytest.mark.slow
def test_files_of_a_killed_save_are_cleared(tmp_path, short):
    out = tmp_path / "stage_1"
    out.mkdir()
    leftover = out / ".last.pt.k1ll3d.tmp"
    leftover.write_bytes(b"half a checkpoint")
    stage.main([*TINY, "--iterations", "1", "--run-dir", str(tmp_path)])
    assert not leftover.exists() and not list(tmp_path.rglob("*.tmp"))


@pytest.mark.slow
def test_a_member_of_a_running_stage_evaluates_from_its_training_state(tmp_path, capsys, short):
    stage.main([*TINY, "--iterations", "1", "--run-dir", str(tmp_path)])
    last = tmp_path / "stage_1" / "last.pt"
    best = load_checkpoint(tmp_path / "stage_1" / "best.pt")
    member = load_checkpoint(tmp_path, stage="1", member=best.member)  # the run dir's last.pt
    assert member.path == last and member.member == best.member
    np.testing.assert_array_equal(member.mentor, best.mentor)
    assert (member.sim, member.pmtg, member.config) == (best.sim, best.pmtg, best.config)
    for part in ("actor_critic", "normalizer"):  # best.pt is the same member after the same iteration
        for name, value in best.policy[part].items():
            torch.testing.assert_close(member.policy[part][name], value, rtol=0, atol=0)
    with pytest.raises(checkpoint.CheckpointError, match="--member"):
        load_checkpoint(last)
    with pytest.raises(checkpoint.CheckpointError, match="holds members 0 to 1"):
        load_checkpoint(last, member=2)
    with pytest.raises(checkpoint.CheckpointError, match="not of"):
        load_checkpoint(tmp_path / "stage_1" / "best.pt", member=0)
    capsys.readouterr()
    evaluation.main(["--checkpoint", str(last), "--member", "1", "--episodes", "1", "--episode-seconds",
                     "0.02"])
    printed = capsys.readouterr().out
    assert "member 1)" in printed
    commit = provenance.describe(checkpoint.load(last)["code"])
    assert re.search(rf"^commit +{re.escape(commit)}$", printed, re.M)


@pytest.mark.slow
def test_resume_keeps_the_columns_of_an_older_metrics_log_aligned(tmp_path, short):
    stage.main([*TINY, "--iterations", "1", "--run-dir", str(tmp_path)])
    log = tmp_path / "stage_1" / "metrics.csv"
    with log.open(newline="") as f:  # as an older version wrote it: an old name, a column fewer
        rows = list(csv.DictReader(f))
    renamed = {"mentor_target_rate": "checkpoint_rate"}
    old = [renamed.get(n, n) for n in stage_metrics.METRIC_FIELDS if n != "reached_gap"]
    with log.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=old, extrasaction="ignore")
        writer.writeheader()
        writer.writerows({**r, "checkpoint_rate": r["mentor_target_rate"]} for r in rows)
    stage.main([*TINY, "--iterations", "2", "--run-dir", str(tmp_path), "--resume"])
    with log.open(newline="") as f:
        reader = csv.DictReader(f)
        header, new_rows = reader.fieldnames, list(reader)
    assert header == list(stage_metrics.METRIC_FIELDS)
    assert [int(r["iteration"]) for r in new_rows] == [0, 0, 1, 1, 2, 2]  # 2: the final evaluation
    assert all(None not in r and None not in r.values() for r in new_rows)  # no row longer or shorter
    assert [r["mentor_target_rate"] for r in new_rows[:2]] == [r["mentor_target_rate"] for r in rows[:2]]
    assert [r["reached_gap"] for r in new_rows[:2]] == ["nan", "nan"]
    assert all(float(r["env_steps"]) > 0 for r in new_rows[2:])


@pytest.mark.slow
def test_resume_takes_an_option_the_run_does_not_record_only_at_its_default(tmp_path, capsys, short):
    argv = [*TINY, "--run-dir", str(tmp_path)]
    stage.main([*argv, "--iterations", "1"])
    out = tmp_path / "stage_1"
    state = checkpoint.load(out / "last.pt")  # as a run started before the option existed saved it
    del state["args"]["running_start"]
    checkpoint.save(state, out / "last.pt")
    config = json.loads((out / "config.json").read_text())
    del config["args"]["running_start"]
    (out / "config.json").write_text(json.dumps(config))
    capsys.readouterr()
    expect_exit(2, stage.main, [*argv, "--iterations", "2", "--resume", "--running-start", "0.5"])
    assert "--running-start 0.5 differs" in error_line(capsys)
    stage.main([*argv, "--iterations", "2", "--resume"])  # the default: what the run did
    assert json.loads((out / "summary.json").read_text())["iterations"] == 2
