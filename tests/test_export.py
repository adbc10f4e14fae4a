"""Exports: the time-sampled USD episode and the ONNX policy (round trip through onnxruntime)."""

import dataclasses
import json

import numpy as np
import onnx
import onnxruntime
import pytest
import torch
from pxr import Usd, UsdGeom

from agile_newton.course import ATTR_COURSE, ATTR_GAP_SIZE, ATTR_GAP_START, ATTR_HURDLE_HEIGHT, ATTR_ROLE
from agile_newton.env import ACTION_DIM, OBS_DIM, OBS_LAYOUT
from agile_newton.learn.ars import ARS, ARSConfig
from agile_newton.learn.ppo import PPO, PPOConfig
from agile_newton.pmtg import PMTGConfig
from agile_newton.sim import SimConfig
from train import checkpoint
from train.evaluation_task import evaluation_task
from train.export_onnx import export_onnx
from train.export_onnx import main as onnx_main
from train.export_usd import main as usd_main
from train.export_usd import write_episode_usd
from train.record import record_episode
from train.stage_result import load_checkpoint

SMALL = PPOConfig(proprio_hidden_dims=(32,), policy_hidden_dims=(32,), value_hidden_dims=(32,))
MENTOR = np.array([0.5, 0.0, 0.1, 0.0, 0.3], np.float32)


def save_result(path, algo, trainer, config, *, stage="1", task="gap"):
    checkpoint.save({"algo": algo, "stage": stage, "course": task, "member": 0,
                     "policy": trainer.member_state_dict(0),
                     "mentor": MENTOR, "config": dataclasses.asdict(config),
                     "sim": dataclasses.asdict(SimConfig()), "pmtg": dataclasses.asdict(PMTGConfig()),
                     "eval_return": 0.0}, path)
    return path


def ppo_checkpoint(path, *, scramble=False, **kwargs):
    """An untrained PPO; ``scramble`` gives it non-trivial statistics and large, partly clipped actions."""
    ppo = PPO(OBS_LAYOUT, OBS_DIM, ACTION_DIM, 1, 1, config=SMALL, device="cpu", seed=0)
    if scramble:
        g = torch.Generator().manual_seed(1)
        with torch.no_grad():
            ppo.normalizer.mean.copy_(torch.randn(1, OBS_DIM, generator=g))
            ppo.normalizer.var.copy_(torch.rand(1, OBS_DIM, generator=g) + 0.1)
            ppo.actor_critic.policy.layers[-1].weight.mul_(300.0)
    return save_result(path, "ppo", ppo, SMALL, **kwargs)


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    """A short recorded episode of an untrained policy with the gap at 2.6 m."""
    policy = load_checkpoint(ppo_checkpoint(tmp_path_factory.mktemp("ckpt") / "best.pt"))
    task = evaluation_task("1", "gap", gap_start=2.6, gap_size=0.7, episode_seconds=0.15)
    record, env = record_episode(policy, task, seed=0)
    return policy, record, env


def test_usd_episode_has_time_sampled_bodies_and_the_course(episode, tmp_path):
    policy, record, env = episode
    path = tmp_path / "episode.usda"
    write_episode_usd(record, env, path, policy=policy)
    stage = Usd.Stage.Open(str(path))
    assert stage.GetTimeCodesPerSecond() == 100 and stage.GetFramesPerSecond() == 100
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0, record.length - 1) == (0, 14)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert stage.GetRootLayer().customLayerData["stage"] == "1"

    bodies = stage.GetPrimAtPath("/Episode/A1").GetChildren()
    assert [b.GetName() for b in bodies][:4] == ["trunk", "FR_hip", "FR_upper", "FR_lower"]
    assert len(bodies) == env.sim.bodies_per_env == 13
    for b, prim in enumerate(bodies):
        for op in UsdGeom.Xformable(prim).GetOrderedXformOps():
            assert op.GetAttr().GetTimeSamples() == list(range(record.length))
        translate = UsdGeom.Xformable(prim).GetOrderedXformOps()[0]
        np.testing.assert_allclose(translate.Get(7), record.body_q[7, b, :3], atol=1e-6)
    gprims = [p for p in Usd.PrimRange(stage.GetPrimAtPath("/Episode/A1")) if p.IsA(UsdGeom.Gprim)]
    kinds = [p.GetTypeName() for p in gprims]
    assert kinds.count("Sphere") == 4 and kinds.count("Cylinder") == 8 and kinds.count("Cube") == 10
    trunk_box = stage.GetPrimAtPath("/Episode/A1/trunk/collision_0")
    bound = UsdGeom.Imageable(trunk_box).ComputeLocalBound(0, UsdGeom.Tokens.default_).ComputeAlignedRange()
    np.testing.assert_allclose(bound.GetSize(), (0.267, 0.194, 0.114), atol=1e-6)

    course = stage.GetPrimAtPath("/Episode/Course")
    assert course.GetAttribute(ATTR_COURSE).Get() == "gap"
    assert course.GetAttribute(ATTR_GAP_START).Get() == pytest.approx(2.6)
    assert course.GetAttribute(ATTR_GAP_SIZE).Get() == pytest.approx(0.7)
    assert course.GetAttribute(ATTR_HURDLE_HEIGHT).Get() == 0.0
    roles = {p.GetAttribute(ATTR_ROLE).Get(): p for p in course.GetChildren()}
    assert set(roles) == {"before", "after"}
    def bounds(prim):
        return UsdGeom.Imageable(prim).ComputeWorldBound(0, UsdGeom.Tokens.default_).ComputeAlignedRange()

    before, after = bounds(roles["before"]), bounds(roles["after"])
    assert before.GetMax()[0] == pytest.approx(2.6) and after.GetMin()[0] == pytest.approx(3.3)

    marker = UsdGeom.Sphere(stage.GetPrimAtPath("/Episode/MentorTarget"))
    assert marker.GetVisibilityAttr().Get(0) == UsdGeom.Tokens.inherited
    position = UsdGeom.Xformable(marker).GetOrderedXformOps()[0].Get()
    np.testing.assert_allclose(position, record.mentor_target, atol=1e-6)


def test_usdc_mentor_target_marker_hides_once_collected(episode, tmp_path):
    policy, record, env = episode
    collected = np.arange(record.length) >= 5
    path = tmp_path / "episode.usdc"
    write_episode_usd(dataclasses.replace(record, collected=collected), env, path)
    stage = Usd.Stage.Open(str(path))
    visibility = UsdGeom.Sphere(stage.GetPrimAtPath("/Episode/MentorTarget")).GetVisibilityAttr()
    assert [visibility.Get(k) for k in (0, 4, 5, 14)] == ["inherited", "inherited", "invisible", "invisible"]
    assert path.read_bytes()[:8] == b"PXR-USDC"


def test_usd_size_stays_small(episode, tmp_path):
    """500 frames (a 5 s episode) of usda stay within a few MB."""
    policy, record, env = episode
    reps = -(-500 // record.length)
    long = dataclasses.replace(record, body_q=np.tile(record.body_q, (reps, 1, 1))[:500],
                               collected=np.tile(record.collected, reps)[:500])
    path = tmp_path / "long.usda"
    write_episode_usd(long, env, path)
    assert path.stat().st_size < 3e6


def test_usd_cli(tmp_path, capsys):
    ckpt = ppo_checkpoint(tmp_path / "best.pt")
    out = tmp_path / "cli.usda"
    usd_main(["--checkpoint", str(ckpt), "--gap-start", "2.3", "--episode-seconds", "0.05",
              "--out", str(out)])
    assert "5 frames" in capsys.readouterr().out
    stage = Usd.Stage.Open(str(out))
    course = stage.GetPrimAtPath("/Episode/Course")
    assert course.GetAttribute(ATTR_GAP_START).Get() == pytest.approx(2.3)
    assert course.GetAttribute(ATTR_GAP_SIZE).Get() == pytest.approx(0.9)


@pytest.mark.parametrize("argv, match", [
    (["--gap-start", "0.1"], "--gap-start 0.1, --gap-size 0.9: gap start 0.1 m: must be at least 0.5 m"),
    (["--gap-start", "5.5"], "a gap from 5.5 m to 6.4 m does not end on the 6 m course"),
    (["--out", "episode.obj"], "--out must end in"),
])
def test_usd_cli_rejects_bad_options(tmp_path, capsys, argv, match):
    with pytest.raises(SystemExit) as exc:
        usd_main(["--checkpoint", str(ppo_checkpoint(tmp_path / "best.pt")), *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and match in err


def _run_onnx(path, obs):
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return session.run(["action"], {"obs": obs.numpy()})[0]


def test_onnx_round_trip_ppo(tmp_path):
    policy = load_checkpoint(ppo_checkpoint(tmp_path / "best.pt", scramble=True))
    path = tmp_path / "policy.onnx"
    error = export_onnx(policy, path)
    assert error <= 1e-5
    trainer = policy.trainer("cpu")
    # another batch size than the check's
    obs = trainer.normalizer.mean[0] + trainer.normalizer.std[0] * torch.randn(7, OBS_DIM)
    expected = trainer.act_deterministic(obs).clamp(-1.0, 1.0).numpy()
    actions = _run_onnx(path, obs)
    np.testing.assert_allclose(actions, expected, atol=1e-5)
    assert np.abs(expected).max() == 1.0 and 0.1 < np.abs(expected).mean() < 1.0  # clipped and not
    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert props["algo"] == "ppo" and '"lidar": [20, 420]' in props["obs_layout"]
    assert json.loads(props["pmtg"])["gait"] == []  # the paper's PMTG: no gait program under the actions


def test_onnx_round_trip_ars(tmp_path):
    config = ARSConfig(hidden_dims=(16, 16))
    ars = ARS(OBS_DIM, ACTION_DIM, 1, config=config, device="cpu", seed=0)
    g = torch.Generator().manual_seed(2)
    ars.params.copy_(torch.randn(ars.params.shape, generator=g) * 0.3)
    ars.normalizer.mean.copy_(torch.randn(1, OBS_DIM, generator=g))
    policy = load_checkpoint(save_result(tmp_path / "best.pt", "ars", ars, config))
    path = tmp_path / "ars.onnx"
    assert export_onnx(policy, path) <= 1e-5
    obs = torch.randn(5, OBS_DIM)
    expected = ars.act_deterministic(obs).clamp(-1.0, 1.0).numpy()
    np.testing.assert_allclose(_run_onnx(path, obs), expected, atol=1e-5)


def test_onnx_cli_writes_next_to_checkpoint(tmp_path, capsys):
    ckpt = ppo_checkpoint(tmp_path / "run" / "stage_3" / "best.pt", stage="3")
    onnx_main(["--checkpoint", str(tmp_path / "run")])
    assert (tmp_path / "run" / "stage_3" / "policy.onnx").is_file()
    assert "max |difference|" in capsys.readouterr().out
    assert ckpt.is_file()
