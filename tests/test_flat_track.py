"""The flat track and its speed measurement."""

import numpy as np
import torch

from agile_newton.env import ACTION_DIM, MentorEnv
from agile_newton.flat_track import GAP_START, flat_task, speeds


def fixed_action(action: torch.Tensor):
    """A policy whose action is the same everywhere."""
    return lambda obs: action.expand(len(obs), ACTION_DIM)


def test_flat_course_keeps_the_gap_at_the_end_and_speeds_are_measured_in_m_per_s():
    env = MentorEnv(2, task=flat_task())
    assert env.curriculum["gap_start_low"] == env.curriculum["gap_start_high"] == GAP_START
    stand = torch.zeros(ACTION_DIM)
    stand[1] = -1.0  # TG amplitude 0: the legs hold the standing pose, the trunk stays put
    still = speeds(fixed_action(stand), env, seed=0)
    assert np.all(np.abs(still["mean_speed"]) < 0.05) and np.all(still["peak_speed"] < 0.3)
    assert not still["fell"].any() and not still["reached_end"].any()
    trot = speeds(fixed_action(torch.zeros(ACTION_DIM)), env, seed=0)  # the TG's trot, about 0.9 m/s
    assert np.all((trot["mean_speed"] > 0.4) & (trot["mean_speed"] < 1.3))
    assert np.all(trot["peak_speed"] >= trot["mean_speed"])
