"""The Newton-PyBullet fidelity benchmark runs both simulators and reports its figures."""

import json

import numpy as np
import pytest

from benchmarks import fidelity


def test_leap_targets_crouch_then_extend():
    targets = fidelity.leap_targets(100)
    assert targets.shape == (100, 12)
    np.testing.assert_allclose(targets[0].reshape(4, 3), [[0.0, 0.8, -2.5]] * 4)
    np.testing.assert_allclose(targets[-1].reshape(4, 3)[:, 2], -0.916297857297, atol=0.01)  # knee limit
    np.testing.assert_allclose(targets[-1].reshape(4, 3)[:, 1], [1.6, 1.6, 2.0, 2.0])


def test_fidelity_runs_both_simulators(tmp_path):
    out = tmp_path / "fidelity.json"
    fidelity.main(
        [
            "--grid", "3.0", "0.5", "0.0",
            "--seconds", "0.3",
            "--settle-seconds", "0.2",
            "--no-leap",
            "--yaw-perturbation", "0.02",
            "--json", str(out),
        ]
    )  # fmt: skip
    result = json.loads(out.read_text())
    assert [row["kind"] for row in result["sequences"]] == ["tg", "standing"]
    assert result["pybullet_foot_ground_mu"] == 0.5 and result["newton_foot_ground_mu"] == 0.5
    assert result["newton_actuator"] == result["pybullet_actuator"] == "ak80-6"
    for row in result["sequences"]:
        for side in ("newton", "pybullet"):
            figures = row[side]
            assert set(figures) == {
                "x_1s", "x_2s", "mean_height", "lateral_drift", "peak_height", "x_2s_perturbed", "spread"
            }  # fmt: skip
            assert all(np.isfinite(v) for v in figures.values())
    heights = result["standing_height"]
    assert abs(heights["newton"] - heights["pybullet"]) < 0.01
    assert result["median_relative_difference_2s"] is not None


def test_pybullet_actuator_ak80_6_and_clip_agree_on_standing():
    """Standing needs a few N m per joint at rest, well below the 12 N m peak: the motor model and
    the plain clip hold the same pose. An unknown actuator is refused."""
    stand = np.tile(np.asarray(fidelity.robot.STANDING_POSE, dtype=np.float32), (30, 1))
    ak80 = fidelity.run_pybullet(stand, 0.0, settle_steps=20, actuator="ak80-6")
    clip = fidelity.run_pybullet(stand, 0.0, settle_steps=20, actuator="clip")
    np.testing.assert_allclose(ak80[:, 2], clip[:, 2], atol=1e-3)
    with pytest.raises(ValueError, match="actuator"):
        fidelity.run_pybullet(stand, 0.0, settle_steps=1, actuator="ideal")
