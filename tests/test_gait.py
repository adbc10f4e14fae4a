"""Gait programs: the PMTG's zero action, and the open-loop search that finds them."""

import json
import math

import numpy as np
import pytest
import torch

from agile_newton.pmtg import ACTION_DIM, GAIT_DIM, GAIT_LAYOUT, PMTG, PMTGConfig
from train import gait_search
from train.stage_result import config_from_dict


def _targets(config: PMTGConfig, action: torch.Tensor, steps: int = 3) -> torch.Tensor:
    tg = PMTG(len(action), device=torch.device("cpu"), config=config)
    out = torch.zeros(len(action), 12)
    for _ in range(steps):
        tg.step(action, 0.01, out)
    return out


def test_gait_program_is_added_to_the_action():
    rng = torch.Generator().manual_seed(0)
    action = torch.rand(4, ACTION_DIM, generator=rng) * 1.2 - 0.6
    tg_only = torch.zeros(GAIT_DIM)
    tg_only[:3] = torch.tensor([0.2, -0.3, 0.1])
    shifted = action.clone()
    shifted[:, :3] += tg_only[:3]
    # TG constants act as an offset of the TG actions
    assert torch.allclose(
        _targets(PMTGConfig(gait=tuple(tg_only.tolist())), action), _targets(PMTGConfig(), shifted)
    )
    # a program of zeros is the paper's PMTG
    assert torch.equal(_targets(PMTGConfig(gait=(0.0,) * GAIT_DIM), action), _targets(PMTGConfig(), action))


def test_gait_residual_series_moves_the_named_joints_of_the_named_legs():
    stand = torch.zeros(1, ACTION_DIM)
    stand[0, 1] = -1.0  # amplitude 0: the TG holds the standing pose
    program = [0.0] * GAIT_DIM
    program[GAIT_LAYOUT.index("front_hip_c")] = 0.5
    program[GAIT_LAYOUT.index("rear_knee_cos")] = 0.25  # phase offset of the rear legs: a half cycle
    config = PMTGConfig(gait=tuple(program), leg_offsets=(0.0, 0.0, 0.5, 0.5))
    tg = PMTG(1, device=torch.device("cpu"), config=config)
    out, base = torch.zeros(1, 12), torch.zeros(1, 12)
    tg.step(stand, 0.01, out)
    PMTG(1, device=torch.device("cpu"), config=PMTGConfig()).step(stand, 0.01, base)
    delta = (out - base).view(4, 3)
    psi_rear = float(tg.phase) + math.pi
    residual = PMTGConfig().residual
    assert torch.allclose(delta[:2, 1], torch.full((2,), 0.5 * residual))  # front hips
    assert torch.allclose(delta[2:, 2], torch.full((2,), 0.25 * residual * math.cos(psi_rear)), atol=1e-6)
    assert torch.count_nonzero(delta[:, 0]) == 0 and torch.count_nonzero(delta[:2, 2]) == 0
    assert torch.count_nonzero(delta[2:, 1]) == 0


def test_gait_must_have_its_width():
    with pytest.raises(ValueError, match="gait takes 15"):
        PMTGConfig(gait=(0.1, 0.2))


def test_a_saved_pmtg_config_without_a_gait_loads_as_the_paper_pmtg():
    saved = {
        "frequency": [1.5, 4.5],
        "amplitude": [0.0, 2.0],
        "height": [-0.4, 0.2],
        "residual": 0.4,
        "swing_stance_ratio": 1.0,
        "leg_offsets": [0.5, 0.0, 0.0, 0.5],
    }
    assert config_from_dict(PMTGConfig, saved, where="best.pt: pmtg") == PMTGConfig()


@pytest.mark.slow
def test_search_writes_a_program_that_evaluate_runs(tmp_path, capsys):
    out = tmp_path / "gait"
    gait_search.main(
        [
            "--out",
            str(out),
            "--population",
            "4",
            "--starts",
            "2",
            "--generations",
            "2",
            "--seconds",
            "0.3",
            "--final-candidates",
            "2",
        ]
    )
    best = json.loads((out / "best.json").read_text())
    assert len(best["pmtg"]["gait"]) == GAIT_DIM and best["final_starts"] == 4
    assert (out / "generations.csv").read_text().count("\n") == 3
    printed = capsys.readouterr().out
    assert "gen   1" in printed and "rank" in printed
    report = tmp_path / "eval.json"
    gait_search.main(
        [
            "--evaluate",
            str(out / "best.json"),
            "--seconds",
            "0.3",
            "--evaluation-starts",
            "3",
            "--json",
            str(report),
        ]
    )
    result = json.loads(report.read_text())
    assert result["starts"] == 3 and 0 <= result["upright"] <= 3
    assert np.isfinite(result["mean_speed"]) and len(result["fell_by_start"]) == 3
    again = tmp_path / "again"  # a search that goes on from the program, around it
    gait_search.main(
        [
            "--out",
            str(again),
            "--start",
            str(out / "best.json"),
            "--population",
            "4",
            "--starts",
            "2",
            "--generations",
            "1",
            "--seconds",
            "0.3",
            "--final-candidates",
            "2",
            "--init-std",
            "0.0",
            "--min-std",
            "0.0",
        ]
    )
    assert json.loads((again / "best.json").read_text())["pmtg"] == best["pmtg"]


def test_evaluate_refuses_a_file_that_is_not_a_program(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"gait": []}')
    with pytest.raises(SystemExit) as exit_info:
        gait_search.main(["--evaluate", str(bad)])
    assert exit_info.value.code == 2
