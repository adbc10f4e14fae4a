"""The policies shipped in ``results/gap_cpu`` load, evaluate and export straight after a clone."""

import dataclasses
import json
from pathlib import Path

import pytest
from pxr import Usd

from agile_newton.env import OBS_DIM
from agile_newton.pmtg import PMTGConfig
from agile_newton.sim import SimConfig
from train import eval as evaluation
from train import export_usd
from train.stage_result import load_checkpoint

RESULTS = Path(__file__).resolve().parents[1] / "results" / "gap_cpu"


@pytest.mark.parametrize("stage", ["3", "baseline"])
def test_shipped_policy_is_a_ppo_stage_result(stage):
    policy = load_checkpoint(RESULTS, stage=stage)
    assert policy.stage == stage and policy.algo == "ppo" and policy.course == "gap"
    summary = json.loads((RESULTS / f"stage_{stage}" / "summary.json").read_text())
    assert summary["env_steps"] > 0
    trainer = policy.trainer("cpu")
    assert trainer.population == 1 and trainer.obs_dim == OBS_DIM  # fits the current env
    # replayed under the settings it was trained with, not today's defaults
    assert policy.sim.robot_inertia == "urdf" and policy.sim.robot_contact.mu == 1.0
    assert policy.sim.course_contact.mu == 1.0 and policy.pmtg.frequency == (2.0, 5.0)
    assert policy.sim != SimConfig() and policy.pmtg != PMTGConfig()
    assert "no longer reproduces" in policy.note
    config = json.loads((RESULTS / f"stage_{stage}" / "config.json").read_text())["args"]
    loaded = json.loads(json.dumps(dataclasses.asdict(policy.sim)))
    assert {k: v for k, v in loaded.items() if k in config["sim"]} == config["sim"]
    # what the run did not record is an option added since, at its default
    defaults = json.loads(json.dumps(dataclasses.asdict(SimConfig())))
    assert all(loaded[k] == defaults[k] for k in loaded.keys() - config["sim"].keys())


def test_shipped_run_dir_evaluates_and_exports(tmp_path):
    out = tmp_path / "eval.json"
    evaluation.main(["--checkpoint", str(RESULTS), "--episodes", "2", "--num-envs", "2",
                     "--episode-seconds", "0.2", "--json", str(out)])
    result = json.loads(out.read_text())
    assert result["trained_stage"] == "3" and result["episodes"] == 2
    usd = tmp_path / "episode.usda"
    export_usd.main(["--checkpoint", str(RESULTS), "--episode-seconds", "0.2", "--gap-start", "2.75",
                     "--out", str(usd)])
    stage = Usd.Stage.Open(str(usd))
    assert stage.GetEndTimeCode() > stage.GetStartTimeCode()
