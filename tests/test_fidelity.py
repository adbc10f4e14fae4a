"""The Newton-PyBullet fidelity benchmark runs both simulators and reports its figures."""

import json

import numpy as np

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
