"""The env's step profile and the comparison of two revisions' env steps, on a few envs."""

import subprocess

import pytest

from benchmarks import env_profile, env_revisions

GIT = ["git", "-C", str(env_revisions.ROOT), "rev-parse", "HEAD"]
IN_GIT = subprocess.run(GIT, capture_output=True).returncode == 0


def test_the_terms_account_for_the_whole_step_and_restore_the_env():
    args = env_profile.Args(num_envs=4, policy_steps=2, warmup_steps=1)
    result = env_profile.run(args)
    terms = result["terms"]
    assert sum(t["cpu_share"] for t in terms.values()) == pytest.approx(1.0)
    assert terms["physics"]["calls_per_step"] == 1.0 and terms["LiDAR scan"]["calls_per_step"] >= 1.0
    assert 0.0 < result["env_over_physics"] < 1.0
    assert result["beyond_physics_cpu_us"] == pytest.approx(result["step_cpu_us"] - result["physics_cpu_us"])


@pytest.mark.skipif(not IN_GIT, reason="the revisions come from this checkout's git history")
def test_two_revisions_take_turns_and_report_their_ratios():
    args = env_revisions.Args(baseline="HEAD", num_envs=2, rounds=2, steps_per_round=1, warmup_steps=1)
    result = env_revisions.run(args)
    assert set(result["revisions"]) == {"baseline", "current"}
    for figures in result["revisions"].values():
        assert figures["env_cpu_us"] > figures["own_cpu_us"] > 0.0
        ratio = figures["own_cpu_us"] / figures["env_cpu_us"]
        assert figures["env_over_own_physics_cpu"] == pytest.approx(ratio)
    assert result["timed_steps"] == 2 and result["env_step_speedup_cpu"] > 0.0
