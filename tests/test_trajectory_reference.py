"""The env's trajectories to the bit: the recorded cases of :mod:`tests.trajectory_reference` replayed.

Each case (the gap and the hurdle course, 4 envs, 90 policy steps over the shipped leap program with
random actions, the physics randomisation on, running starts, half the mentor observations dropped,
falls and time-outs, on the hurdle replayed starts) must give every step's observations, rewards,
endings, joint state and step info with the same bytes as when it was recorded. The env's step is
one fixed sequence of float operations on the CPU (torch with one thread, Warp's CPU kernels), so
any change of an operation, of its order or of a kernel's rounding shows here; a change meant to
change the trajectories rewrites the reference (``python -m tests.trajectory_reference``). The bits
are the recording machine's: on another machine (another CPU, torch or Warp) trajectories that part
skip the test with what to do.
"""

import numpy as np
import pytest

from tests import trajectory_reference as reference


@pytest.mark.parametrize("course", sorted(reference.PROGRAMS))
def test_the_env_gives_the_recorded_trajectories_to_the_bit(course):
    expected = reference.load(course)
    frames = reference.record(course)
    recorded = reference.stored(frames)
    assert sorted(recorded) == sorted(expected)
    here, there = str(recorded.pop("machine")), str(expected.pop("machine"))
    for name, value in recorded.items():
        if name.endswith("@reset"):
            np.testing.assert_array_equal(value, expected[name], err_msg=f"{course}: {name}")
    parted = {}
    for key in (k for k in recorded if k.endswith("@sha256")):
        differs = np.flatnonzero(recorded[key] != expected[key])
        if differs.size:
            parted[key.removesuffix("@sha256")] = int(differs[0])
    if parted and here != there:
        pytest.skip(f"recorded on {there}, this is {here}: record it here (tests/trajectory_reference.py)")
    if parted:
        first = min(parted.values())
        name = min(parted, key=parted.get)
        where = {}
        for key in ("q", "qd", "reward"):
            gap = np.abs(recorded[key][first].astype(np.float64) - expected[key][first])
            where[key] = float(np.nanmax(gap))
        pytest.fail(
            f"{course}: the trajectories part at step {first} in {name} "
            f"(first steps that differ: {parted}; largest differences there: {where})"
        )
