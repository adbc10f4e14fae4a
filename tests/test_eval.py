"""Evaluation: checkpoint loading, the per-stage protocol, first-episode outcomes, CLI and JSON."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from agile_newton.env import ACTION_DIM, OBS_DIM, OBS_LAYOUT
from agile_newton.episode_record import OUTCOMES
from agile_newton.learn.ppo import PPO, PPOConfig
from agile_newton.pmtg import PMTGConfig
from agile_newton.sim import SimConfig
from train import checkpoint
from train.eval import EvalArgs, evaluate, main, summarize
from train.evaluation_task import evaluation_task
from train.record import EpisodeResults
from train.stage_result import load_checkpoint, resolve_checkpoint

SMALL = PPOConfig(proprio_hidden_dims=(32,), policy_hidden_dims=(32,), value_hidden_dims=(32,))


def write_checkpoint(path, *, stage="1", task="gap", config=SMALL, lists=False):
    """An untrained PPO policy saved as ``python -m train.stage`` saves its best member."""
    ppo = PPO(OBS_LAYOUT, OBS_DIM, ACTION_DIM, 1, 1, config=config, device="cpu", seed=0)
    values = dataclasses.asdict(config)
    if lists:
        values = {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()}
    checkpoint.save({"algo": "ppo", "stage": stage, "course": task, "member": 0,
                     "policy": ppo.member_state_dict(0),
                     "mentor": np.array([0.5, 0.0, 0.1, 0.0, 0.3], np.float32), "config": values,
                     "sim": dataclasses.asdict(SimConfig()), "pmtg": dataclasses.asdict(PMTGConfig()),
                     "eval_return": 0.0}, path)
    return path


def test_run_dir_resolution(tmp_path):
    run = tmp_path / "run"
    write_checkpoint(run / "stage_1" / "best.pt", stage="1")
    assert resolve_checkpoint(run) == run / "stage_1" / "best.pt"
    write_checkpoint(run / "stage_2" / "best.pt", stage="2", lists=True)
    assert resolve_checkpoint(run) == run / "stage_2" / "best.pt"
    assert resolve_checkpoint(run, stage="1") == run / "stage_1" / "best.pt"
    loaded = load_checkpoint(run)
    assert loaded.stage == "2" and loaded.algo == "ppo" and loaded.config == SMALL  # lists became tuples
    obs = torch.zeros(3, OBS_DIM)
    assert loaded.trainer("cpu").act_deterministic(obs).shape == (3, ACTION_DIM)
    with pytest.raises(checkpoint.CheckpointError, match="stage_3/best.pt"):
        resolve_checkpoint(run, stage="3")



def test_older_field_names_are_translated_on_load(tmp_path):
    path = write_checkpoint(tmp_path / "best.pt", task="hurdle")
    data = checkpoint.load(path)
    data["task"] = data.pop("course")  # as older versions saved the course name
    data["args"] = {"task": "hurdle", "seed": 3}
    torch.save(data, path)
    saved = checkpoint.load(path)
    assert saved["course"] == "hurdle" and "task" not in saved
    assert saved["args"] == {"course": "hurdle", "seed": 3}
    assert load_checkpoint(path).course == "hurdle"
    task_config = {"task": {"course": "gap", "dropout": 0.0}}  # config.json: "task" is the task config
    assert checkpoint.current_names(task_config) == task_config

@pytest.mark.parametrize("content, match", [
    (None, "not found"),
    (b"not a torch file", "corrupt"),
    ({"trainer": {}, "iteration": 1}, "last.pt"),
    ({"algo": "ppo", "stage": "1"}, "missing"),
])
def test_bad_checkpoints_raise(tmp_path, content, match):
    path = tmp_path / "best.pt"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        checkpoint.save(content, path)
    with pytest.raises(checkpoint.CheckpointError, match=match):
        load_checkpoint(path)


def test_policy_that_does_not_fit_its_config_raises(tmp_path):
    path = write_checkpoint(tmp_path / "best.pt")
    data = checkpoint.load(path)
    data["config"]["policy_hidden_dims"] = (64,)
    checkpoint.save(data, path)
    with pytest.raises(checkpoint.CheckpointError, match="does not match"):
        load_checkpoint(path).trainer("cpu")


def test_evaluation_protocol():
    s1, s2, s3, base = (evaluation_task(s, "gap") for s in ("1", "2", "3", "baseline"))
    assert (s1.gap_start.low, s1.gap_start.high.end) == (2.0, 2.0)
    for task in (s2, s3, base):
        assert (task.gap_start.low, task.gap_start.high.end) == (2.0, 3.0)
    for task in (s1, s2, s3, base):
        assert task.gap_size.low == task.gap_size.high.end == 0.9
    assert s1.dropout.end == s2.dropout.end == 0.0 and s3.dropout.end == base.dropout.end == 1.0
    assert s3.use_mentor and not base.use_mentor
    hurdle = evaluation_task("3", "hurdle", gap_start=2.4, episode_seconds=0.5)
    assert hurdle.course == "hurdle" and hurdle.gap_size.low == 0.45
    assert hurdle.gap_start.low == hurdle.gap_start.high.end == 2.4 and hurdle.episode_seconds == 0.5


def test_untrained_policy_fails_the_final_task_and_writes_json(tmp_path, device, capsys):
    path = write_checkpoint(tmp_path / "best.pt", stage="3")
    out = tmp_path / "eval.json"
    main(["--checkpoint", str(path), "--episodes", "3", "--num-envs", "2", "--episode-seconds", "0.3",
          "--device", device, "--json", str(out)])
    printed = capsys.readouterr().out
    assert "success" in printed and "stage 3" in printed
    result = json.loads(out.read_text())
    assert result["episodes"] == 3  # two batches of 2 envs, the fourth episode dropped
    assert result["success_rate"] == 0.0
    assert sum(result[f"{name}_rate"] for name in OUTCOMES) == pytest.approx(1.0)
    assert np.isfinite(result["mean_return"]) and result["mean_length"] <= 30
    assert result["mentor_target_observed"] is False and result["gap_start_range"] == [2.0, 3.0]
    episodes = result["per_episode"]
    assert len(episodes) == 3
    assert all(2.0 <= e["gap_start"] <= 3.0 and e["outcome"] in OUTCOMES for e in episodes)
    assert len({e["gap_start"] for e in episodes}) == 3  # drawn per env and per batch
    assert all(abs(e["max_x"]) < 0.5 for e in episodes)  # 0.3 s from the start at x = 0
    assert result["reached_gap_rate"] == result["crossed_gap_rate"] == 0.0


def test_summary_counts_gap_progress_whatever_the_outcome():
    names = ("success", "fell_into_gap", "timeout", "fell_over")
    outcome = np.array([OUTCOMES.index(name) for name in names])
    results = EpisodeResults(
        outcome=outcome,
        episode_return=np.array([10.0, 3.0, 4.0, 1.0]),
        length=np.array([300, 150, 400, 50]),
        mean_forward_speed=np.array([2.0, 1.5, 1.2, 0.5]),
        max_x=np.array([6.0, 2.4, 3.5, 0.8]),
        gap_start=np.array([2.0, 2.2, 2.5, 2.0]),
        gap_size=np.full(4, 0.9),
        nonfinite_actions=np.array([0, 0, 3, 0]),
        hurdle_touched=np.zeros(4, dtype=bool),
        com_peak=np.array([0.4, 0.3, 0.35, np.nan]),
    )
    summary = summarize(results)
    assert summary["success_rate"] == summary["fell_into_gap_rate"] == summary["timeout_rate"] == 0.25
    assert summary["reached_gap_rate"] == 0.75  # all but the early fall
    assert summary["crossed_gap_rate"] == 0.5  # the success and the timeout beyond the gap
    assert summary["cleared_gap_rate"] == 0.25  # the success; the timeout got only 0.1 m past the edge
    assert summary["mean_max_x"] == pytest.approx(3.175)
    assert summary["nonfinite_action_steps"] == 3 and summary["nonfinite_action_episodes"] == 1
    # on the gap course no toe touches a hurdle: the clean success is the success
    assert summary["clean_success_rate"] == summary["success_rate"] and summary["hurdle_touch_rate"] == 0.0
    assert summary["median_com_peak"] == pytest.approx(0.4)  # of the one success


def test_clean_success_leaves_out_the_successes_that_touched_the_hurdle():
    outcome = np.array([OUTCOMES.index(name) for name in ("success", "success", "success", "fell_over")])
    results = EpisodeResults(
        outcome=outcome,
        episode_return=np.zeros(4),
        length=np.full(4, 300),
        mean_forward_speed=np.ones(4),
        max_x=np.array([6.0, 6.0, 6.0, 2.3]),
        gap_start=np.full(4, 2.0),
        gap_size=np.full(4, 0.45),
        nonfinite_actions=np.zeros(4, dtype=int),
        hurdle_touched=np.array([False, True, False, True]),
        com_peak=np.array([0.5, 0.4, 0.45, 0.6]),
    )
    summary = summarize(results)
    assert summary["success_rate"] == 0.75 and summary["clean_success_rate"] == 0.5
    assert summary["hurdle_touch_rate"] == 0.5
    assert summary["median_com_peak"] == pytest.approx(0.45)  # the successes' 0.5, 0.4 and 0.45
    none = summarize(dataclasses.replace(results, outcome=np.full(4, OUTCOMES.index("fell_over"))))
    assert none["median_com_peak"] is None and none["clean_success_rate"] == 0.0


def test_evaluate_overrides_stage_and_course(tmp_path, device):
    path = write_checkpoint(tmp_path / "best.pt", stage="3")
    result = evaluate(EvalArgs(checkpoint=path, stage="1", course="hurdle", episodes=1, num_envs=1,
                               episode_seconds=0.05, device=device))
    assert result["stage"] == "1" and result["trained_stage"] == "3" and result["course"] == "hurdle"
    assert result["mentor_target_observed"] is True and result["gap_size"] == 0.45
    assert result["episodes"] == 1 and result["mean_length"] == 5
    smaller = evaluate(EvalArgs(checkpoint=path, gap_size=0.5, episodes=1, num_envs=1, episode_seconds=0.05,
                                device=device))
    assert smaller["gap_size"] == 0.5 and smaller["stage"] == "3"


def test_action_noise_perturbs_the_policy_repeatably(tmp_path, device):
    path = write_checkpoint(tmp_path / "best.pt")
    options = dict(checkpoint=path, episodes=2, num_envs=2, episode_seconds=0.3, device=device)
    clean = evaluate(EvalArgs(**options))
    noisy, again = (evaluate(EvalArgs(**options, action_noise=0.5)) for _ in range(2))
    assert clean["action_noise"] == 0.0 and noisy["action_noise"] == 0.5
    assert noisy["per_episode"] == again["per_episode"]  # drawn from the seed
    assert [e["max_x"] for e in noisy["per_episode"]] != [e["max_x"] for e in clean["per_episode"]]


def test_program_alone_acts_with_zeros_whatever_the_policy(tmp_path, device):
    loud = write_checkpoint(tmp_path / "loud.pt", config=dataclasses.replace(SMALL, policy_output_gain=1.0))
    zero_gain = write_checkpoint(tmp_path / "0.pt", config=dataclasses.replace(SMALL, policy_output_gain=0.0))
    options = dict(episodes=2, num_envs=2, episode_seconds=0.3, device=device)
    own = evaluate(EvalArgs(checkpoint=loud, **options))
    alone = evaluate(EvalArgs(checkpoint=loud, program_alone=True, **options))
    zero = evaluate(EvalArgs(checkpoint=zero_gain, **options))
    assert alone["program_alone"] and not own["program_alone"]
    assert alone["per_episode"] == zero["per_episode"] != own["per_episode"]
    noisy = evaluate(EvalArgs(checkpoint=loud, program_alone=True, action_noise=0.5, **options))
    assert noisy["per_episode"] != alone["per_episode"]  # the noise is added to the zero action


def test_friction_sets_every_contacts_friction_and_the_json_says_which(tmp_path, device, capsys):
    path = write_checkpoint(tmp_path / "best.pt", stage="3")
    options = dict(checkpoint=path, episodes=2, num_envs=2, episode_seconds=0.3, device=device)
    trained = evaluate(EvalArgs(**options))
    slippery = evaluate(EvalArgs(**options, friction=0.2))
    assert trained["friction"] == 0.5 and slippery["friction"] == pytest.approx(0.2)
    assert [e["max_x"] for e in trained["per_episode"]] != [e["max_x"] for e in slippery["per_episode"]]
    for key in ("clean_success_rate", "hurdle_touch_rate", "median_com_peak"):
        assert key in slippery
    main(["--checkpoint", str(path), "--episodes", "1", "--num-envs", "1", "--episode-seconds", "0.05",
          "--friction", "0.9", "--device", device])
    printed = capsys.readouterr().out
    assert "friction 0.9" in printed and "clean success" in printed and "median CoM peak" in printed


@pytest.mark.parametrize("argv, match", [
    (["--checkpoint", "/nonexistent/best.pt"], "checkpoint not found"),
    (["--episodes", "0"], "--episodes must be positive"),
    (["--action-noise", "-0.1"], "--action-noise must be a finite std >= 0"),
    (["--friction", "-0.5"], "--friction must be a finite coefficient >= 0"),
])
def test_cli_errors_are_one_line_with_exit_code_2(tmp_path, capsys, argv, match):
    if "--checkpoint" not in argv:
        argv = ["--checkpoint", str(write_checkpoint(tmp_path / "best.pt")), *argv]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and match in err and "\n" not in err
