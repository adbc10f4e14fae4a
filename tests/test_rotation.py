"""Quaternion helpers: known rotations, the inverse round trip, roll-pitch-yaw, poses."""

import math

import torch

from agile_newton.rotation import quat_rotate, quat_rotate_inverse, quat_to_rpy, transform_points

HALF = math.sqrt(0.5)
ABOUT_Z = torch.tensor([0.0, 0.0, HALF, HALF], dtype=torch.float64)  # +90 deg about z, xyzw
ABOUT_X = torch.tensor([HALF, 0.0, 0.0, HALF], dtype=torch.float64)  # +90 deg about x


def _vec(*v: float) -> torch.Tensor:
    return torch.tensor(v, dtype=torch.float64)


def test_known_rotations():
    torch.testing.assert_close(quat_rotate(ABOUT_Z, _vec(1.0, 0.0, 0.0)), _vec(0.0, 1.0, 0.0))
    torch.testing.assert_close(quat_rotate(ABOUT_X, _vec(0.0, 1.0, 0.0)), _vec(0.0, 0.0, 1.0))
    torch.testing.assert_close(quat_rotate_inverse(ABOUT_Z, _vec(0.0, 1.0, 0.0)), _vec(1.0, 0.0, 0.0))
    identity = _vec(0.0, 0.0, 0.0, 1.0)
    torch.testing.assert_close(quat_rotate(identity, _vec(0.3, -0.2, 0.1)), _vec(0.3, -0.2, 0.1))


def test_inverse_round_trip_broadcasts_over_batches():
    gen = torch.Generator().manual_seed(0)
    quat = torch.nn.functional.normalize(torch.randn(5, 1, 4, generator=gen, dtype=torch.float64), dim=-1)
    v = torch.randn(3, 3, generator=gen, dtype=torch.float64)  # (3, 3) against (5, 1, 4): (5, 3, 3)
    world = quat_rotate(quat, v)
    assert world.shape == (5, 3, 3)
    torch.testing.assert_close(quat_rotate_inverse(quat, world), v.expand(5, 3, 3))
    torch.testing.assert_close(
        torch.linalg.vector_norm(world, dim=-1), torch.linalg.vector_norm(v, dim=-1).expand(5, 3)
    )


def test_transform_points():
    pose = torch.cat((_vec(1.0, 2.0, 3.0), ABOUT_Z))
    torch.testing.assert_close(transform_points(pose, _vec(0.0, -1.0, 0.5)), _vec(2.0, 2.0, 3.5))


def test_rpy_of_known_quaternions():
    roll, pitch, yaw = quat_to_rpy(ABOUT_X)
    torch.testing.assert_close(torch.stack((roll, pitch, yaw)), _vec(math.pi / 2, 0.0, 0.0))
    # yaw 0.3, then pitch -0.2, then roll 0.1 (intrinsic z-y'-x'')
    r, p, y = 0.1, -0.2, 0.3
    cr, sr, cp, sp, cy, sy = (f(a / 2) for a in (r, p, y) for f in (math.cos, math.sin))
    quat = _vec(
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )
    torch.testing.assert_close(torch.stack(quat_to_rpy(quat)), _vec(r, p, y))
    # the same orientation read from a rotated axis: yaw turns the body's x axis in the world
    heading = quat_rotate(quat, _vec(1.0, 0.0, 0.0))
    assert math.isclose(math.atan2(heading[1], heading[0]), y, abs_tol=1e-12)
