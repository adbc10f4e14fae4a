"""The physics profile and the physics-options A/B, on a few worlds."""

import pytest

from agile_newton.sim import SimConfig
from benchmarks import physics_options, physics_profile


def test_kernels_are_sorted_into_the_stages_of_a_step():
    assert (
        physics_profile.stage_of("mujoco_warp._src.solver.linesearch._linesearch_kernel")
        == "solver: line search"
    )
    assert (
        physics_profile.stage_of("mujoco_warp._src.solver._update_gradient")
        == "solver: iterations and set-up"
    )
    assert physics_profile.stage_of("newton._src.geometry.narrow_phase.kernel") == "collision (Newton)"
    assert physics_profile.stage_of("kernels.actuator.ak80_6_actuator_kernel") == "PD and actuator (ours)"
    assert physics_profile.stage_of("somewhere.else") == "other"


def test_the_profile_accounts_for_the_whole_physics_step():
    args = physics_profile.Args(num_envs=2, policy_steps=1, warmup_steps=1, states=("explore",))
    result = physics_profile.run(args)["explore"]
    stages = result["stages"]
    assert sum(s["share"] for s in stages.values()) == pytest.approx(1.0)
    assert stages["Python outside kernels"]["share"] > 0.0
    assert stages["PD and actuator (ours)"]["launches_per_physics_step"] == 2  # PD and the actuator
    assert result["launches_per_physics_step"] > 50
    assert result["solver_loops_per_physics_step"] >= 1


def test_variants_combine_and_unknown_ones_are_refused():
    assert physics_options.variant_config("implicitfast+no_graph") == SimConfig(
        integrator="implicitfast", graph=False
    )
    with pytest.raises(ValueError, match="unknown variant 'warp9'"):
        physics_options.variant_config("cg+warp9")


def test_the_ab_compares_every_variant_with_the_defaults():
    args = physics_options.Args(
        num_envs=2, variants=("before",), states=("gait",), rounds=2, warmup_steps=1, reference_steps=50
    )
    result = physics_options.run(args)
    gait = result["gait"]
    assert set(gait) == {"default", "before"}
    assert gait["default"]["over_default"] == 1.0
    # the old defaults step the same gait up to float rounding
    assert gait["before"]["trunk_from_default_m"]["p90"] < 1e-5
    assert set(result["mujoco_c_steps_per_s"]) == {"default", "before"}
