"""``--init-from``: stage 1 and the baseline start from another run's stage result; best.pt records
the observation layout and action width, and a file for another env is one error line."""

import dataclasses
import json
from pathlib import Path

import pytest
import torch
from short_task import short_task

from agile_newton.env import MentorEnv
from agile_newton.learn import runner
from train import checkpoint, stage, stage_options, stage_resume
from train.stage_result import load_checkpoint

TINY = ["--num-envs", "4", "--population", "2", "--iterations", "1", "--ppo.num-steps-per-env", "4",
        "--ppo.num-learning-epochs", "1", "--ppo.num-mini-batches", "1", "--eval-envs-per-member", "1"]
ONE_DIRECTION = ["--ars.num-directions", "1", "--ars.num-top-directions", "1"]



def _clone(state):
    if isinstance(state, torch.Tensor):
        return state.clone()
    return {key: _clone(value) for key, value in state.items()} if isinstance(state, dict) else state


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """The best.pt of a one-iteration stage 1 over the plain PMTG (the policy trained elsewhere).

    ``--init-from`` trains over no leap program unless told (``--leap-program shipped`` resolves to none).
    """
    run_dir = tmp_path_factory.mktemp("source")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(stage_options, "make_task", short_task)
        stage.main([*TINY, "--seed", "3", "--leap-program", "None", "--run-dir", str(run_dir)])
    return run_dir / "stage_1" / "best.pt"


@pytest.mark.slow
@pytest.mark.parametrize("stage_name", ["1", "baseline"])
def test_every_member_starts_from_the_source_policy(source, tmp_path, monkeypatch, stage_name):
    monkeypatch.setattr(stage_options, "make_task", short_task)
    first = []
    original = runner.ppo_rollout

    def rollout(trainer, env, obs):
        if not first:
            first.append(_clone(trainer.state_dict()))
        return original(trainer, env, obs)

    monkeypatch.setattr(runner, "ppo_rollout", rollout)
    stage.main([*TINY, "--stage", stage_name, "--init-from", str(source), "--run-dir", str(tmp_path),
                "--ppo.init-noise-std", "0.03"])
    policy = checkpoint.load(source)["policy"]
    assert not torch.allclose(policy["actor_critic"]["log_std"].exp(), torch.tensor(0.03))
    for part in ("actor_critic", "normalizer"):
        for name, value in policy[part].items():
            if name == "log_std":  # the run's own exploration noise
                value = torch.full_like(value, 0.03).log()
            for p in range(2):
                torch.testing.assert_close(first[0][part][name][p], value, rtol=0, atol=0, msg=name)
    config = json.loads((tmp_path / f"stage_{stage_name}" / "config.json").read_text())
    assert config["args"]["init_from"] == str(source)
    best = checkpoint.load(tmp_path / f"stage_{stage_name}" / "best.pt")
    assert best["obs_layout"] == {name: list(span) for name, span in MentorEnv.obs_layout.items()}
    assert best["action_dim"] == MentorEnv.action_dim


def _edited(source, tmp_path, edit) -> str:
    data = checkpoint.load(source)
    edit(data)
    path = tmp_path / "edited.pt"
    checkpoint.save(data, path)
    return str(path)


def _other_layout(data):
    data["obs_layout"]["lidar"][1] += 1


def _older_and_wider(data):
    del data["obs_layout"], data["action_dim"]
    for key in ("mean", "var"):
        value = data["policy"]["normalizer"][key]
        data["policy"]["normalizer"][key] = torch.cat((value, value[:1]))


@pytest.mark.slow
@pytest.mark.parametrize(
    "edit, options, message",
    [
        (_other_layout, [], "another observation layout than this env's (differing in lidar)"),
        (lambda d: d.update(action_dim=12), [], "trained for 12 actions; this env takes 15"),
        (_older_and_wider, [], f"its policy reads {MentorEnv.obs_dim + 1} observations"),
        (None, ["--ppo.policy-hidden-dims", "64", "32"], "does not match the network of these options"),
        (None, ["--pmtg.frequency", "1.0", "4.0"], "other --pmtg settings"),
        (None, ["--algo", "ars", *ONE_DIRECTION], "trained with ppo, not --algo ars"),
        (None, ["--stage", "2"], "--init-from warm-starts stage 1 or the baseline"),
    ],
    ids=["obs-layout", "action-dim", "older-file-other-width", "other-network", "pmtg", "algo", "stage-2"],
)
def test_a_source_that_does_not_fit_is_one_error_line(source, tmp_path, capsys, edit, options, message):
    path = str(source) if edit is None else _edited(source, tmp_path, edit)
    run_dir = tmp_path / "run"
    with pytest.raises(SystemExit) as exc:
        stage.main([*TINY, *options, "--init-from", path, "--run-dir", str(run_dir)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], err
    assert not run_dir.exists()


def test_an_older_result_without_a_layout_passes_by_its_input_width():
    path = Path(__file__).resolve().parents[1] / "results" / "gap_cpu" / "stage_baseline" / "best.pt"
    assert "obs_layout" not in checkpoint.load(path)  # written before best.pt recorded it
    old = load_checkpoint(path)
    args = stage_options.StageArgs(
        stage="baseline", init_from=path, sim=old.sim, pmtg=old.pmtg, ppo=old.config
    )
    assert stage_resume.warm_start(path, args).path == path
    narrower = dataclasses.replace(old.config, proprio_hidden_dims=(64, 32))
    with pytest.raises(checkpoint.CheckpointError, match="does not match the network of these options"):
        stage_resume.warm_start(path, dataclasses.replace(args, ppo=narrower))
