"""Mentors that pay only for a leap, and members ranked by cleared rate before return."""

import itertools

import numpy as np
import pytest

from agile_newton.task import LEAP_MENTOR_RANGES, WALKING_HEIGHT, MentorRanges
from train.search import SearchConfig, plan_exploits, rank_members

TRUNK_AT_EDGE_HEIGHT = 0.27
"""Trunk height of the standing A1 [m]."""


@pytest.mark.parametrize("gap_size", [0.1, 0.3, 0.6, 0.9])
def test_leap_targets_are_out_of_reach_from_the_near_edge(gap_size):
    r = LEAP_MENTOR_RANGES
    for m1, m2, m3, m4, m5 in itertools.product(r.m1, r.m2, r.m3, r.m4, r.m5):  # the corners of the box
        dx = gap_size * m1 + m2  # from the near edge
        dz = WALKING_HEIGHT + gap_size * m3 + m4 - TRUNK_AT_EDGE_HEIGHT
        assert dz > 0.0 and dx - m5 >= 0.1 - 1e-9
    paper = MentorRanges()
    assert paper.m2[0] + paper.m1[0] * gap_size < paper.m5[1]  # the paper's ranges hold reachable targets


def test_ranking_by_cleared_rate_puts_a_member_that_leaps_above_one_that_collects_and_falls():
    returns = np.array([6.3, 2.3, 5.2, 2.2])  # members 0 and 2 collect the bonus and fall in
    cleared = np.array([0.0, 0.1, 0.0, 0.1])
    assert rank_members(returns, cleared, ranking="return")[-1] == 0
    order = rank_members(returns, cleared, ranking="cleared")
    assert order.tolist() == [2, 0, 3, 1]  # worst first: rate first, return among equal rates
    assert rank_members(np.array([1.0, np.nan]), np.array([np.nan, 0.5]), ranking="cleared")[-1] == 1
    with pytest.raises(ValueError):
        rank_members(returns, None, ranking="cleared")


def test_pbt_copies_from_the_members_that_clear():
    returns = np.array([6.0, 5.0, 1.0, 0.5])
    cleared = np.array([0.0, 0.0, 0.3, 0.2])
    mentors = np.tile(np.array([0.5, 0.0, 0.1, 0.0, 0.3], np.float32), (4, 1))
    exploits = plan_exploits(
        returns,
        mentors,
        cleared=cleared,
        config=SearchConfig(kind="pbt", ranking="cleared", fraction=0.5),
        ranges=MentorRanges(),
        seed=0,
        iteration=19,
    )
    assert sorted(e.target for e in exploits) == [0, 1]
    assert {e.source for e in exploits} <= {2, 3}
