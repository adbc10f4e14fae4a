"""Foot contact: the ground outside the gap, the hurdle's top, nothing over the rest of the gap."""

import torch
import warp as wp

from agile_newton.course import GAP_SIZE, HURDLE_HEIGHT, HURDLE_THICKNESS
from agile_newton.env import MentorEnv
from agile_newton.feet import FOOT_CONTACT_CLEARANCE, far_side_contacts, foot_contacts, surface_height
from agile_newton.task import make_task

RADIUS = torch.full((4,), 0.02)
GAP_START = 2.0
HURDLE_CENTRE = GAP_START + 0.5 * GAP_SIZE["hurdle"]


def test_surface_height_of_both_courses():
    x = torch.tensor([0.0, 1.99, 2.05, HURDLE_CENTRE, 2.44, 3.0])
    gap = surface_height(x, gap_start=GAP_START, gap_size=0.45)
    inf = torch.inf
    torch.testing.assert_close(gap, torch.tensor([0.0, 0.0, -inf, -inf, -inf, 0.0]))
    hurdle = surface_height(x, gap_start=GAP_START, gap_size=0.45, hurdle_height=HURDLE_HEIGHT)
    torch.testing.assert_close(hurdle, torch.tensor([0.0, 0.0, -inf, HURDLE_HEIGHT, -inf, 0.0]))


def test_contact_on_the_hurdle_course_per_env():
    """Env 0 runs the hurdle course, env 1 the same gap without its hurdle; four feet each."""
    beside = HURDLE_CENTRE + 0.5 * HURDLE_THICKNESS + 0.05  # over the gap, behind the hurdle wall
    rest = 0.02 + 0.5 * FOOT_CONTACT_CLEARANCE  # sphere centre height of a foot resting on z = 0
    feet = torch.tensor(
        [
            (HURDLE_CENTRE, 0.0, HURDLE_HEIGHT + rest),  # on the hurdle's top
            (beside, 0.0, rest),  # over the gap beside the hurdle, at ground height
            (beside, 0.0, HURDLE_HEIGHT + rest),  # ... and at the hurdle's height
            (1.0, 0.0, rest),  # on the ground before the gap
        ]
    ).expand(2, 4, 3)
    contacts = foot_contacts(
        feet,
        RADIUS,
        gap_start=torch.tensor([[GAP_START], [GAP_START]]),
        gap_size=torch.full((2, 1), GAP_SIZE["hurdle"]),
        hurdle_height=torch.tensor([[HURDLE_HEIGHT], [0.0]]),
    )
    assert contacts.tolist() == [[True, False, False, True], [False, False, False, True]]
    # a foot beyond the clearance does not touch, on the hurdle or on the ground
    lifted = feet[0] + torch.tensor([0.0, 0.0, FOOT_CONTACT_CLEARANCE])
    assert not foot_contacts(
        lifted, RADIUS, gap_start=GAP_START, gap_size=GAP_SIZE["hurdle"], hurdle_height=HURDLE_HEIGHT
    ).any()


def test_toe_positions_are_in_leg_order_about_the_trunk():
    env = MentorEnv(2)
    env.reset(seed=0)
    toes = env.toe_positions()
    assert toes.shape == (2, 4, 3)
    trunk = wp.to_torch(env.sim.joint_q)[:, :2]  # the trunk's free joint: x, y first
    side = torch.sign(toes[..., :2] - trunk[:, None])  # (front +x / rear -x, left +y / right -y)
    expected = torch.tensor([[1.0, -1.0], [1.0, 1.0], [-1.0, -1.0], [-1.0, 1.0]])  # FR FL RR RL
    assert (side == expected).all()
    torch.testing.assert_close(env.toe_radius, RADIUS)


def test_a_foot_on_the_hurdle_is_no_flight_of_the_env_and_a_hurdle_touch():
    env = MentorEnv(1, task=make_task("1", "hurdle"))
    env.reset(seed=0)
    body_q = env._body_q[:, : env.sim.bodies_per_env]

    def place_front_foot(x: float, bottom: float) -> None:
        feet = env.toe_positions()[0]
        front = int(torch.argmax(feet[:, 0]))
        body_q[..., 0] += x - feet[front, 0]
        body_q[..., 2] += bottom + env.toe_radius[front] - feet[front, 2]

    assert not env.hurdle_touch().any()
    place_front_foot(HURDLE_CENTRE, HURDLE_HEIGHT + 0.5 * FOOT_CONTACT_CLEARANCE)
    assert not env._in_flight().any()  # the front foot stands on the hurdle's top; the others hang
    assert env.hurdle_touch().all()
    place_front_foot(HURDLE_CENTRE + HURDLE_THICKNESS, HURDLE_HEIGHT + 0.5 * FOOT_CONTACT_CLEARANCE)
    assert env._in_flight().all()  # beside the hurdle it is over the open gap
    assert not env.hurdle_touch().any()


def test_far_side_contacts_are_the_ground_past_the_far_edge_only():
    rest = 0.02 + 0.5 * FOOT_CONTACT_CLEARANCE
    far = GAP_START + GAP_SIZE["gap"]
    feet = torch.tensor(
        [
            (1.0, 0.0, rest),  # the ground before the gap
            (far + 0.1, 0.0, rest),  # the ground past it
            (far + 0.1, 0.0, rest + FOOT_CONTACT_CLEARANCE),  # past it, in the air
            (far - 0.1, 0.0, rest),  # over the gap
        ]
    )
    touching = far_side_contacts(feet, RADIUS, gap_start=GAP_START, gap_size=GAP_SIZE["gap"])
    assert touching.tolist() == [False, True, False, False]


def test_far_side_touch_of_the_env_is_a_front_foot_on_the_far_side():
    env = MentorEnv(1)
    env.reset(seed=0)
    body_q = env._body_q[:, : env.sim.bodies_per_env]
    far = float(env._gap_start[0] + env._gap_size[0])
    assert not env.far_side_touch().any()  # at the start, before the gap

    def place_front_feet(x: float) -> None:  # the foremost front toe at x, the lowest one resting
        front = env.toe_positions()[0, :2]
        body_q[..., 0] += x - front[:, 0].max()
        body_q[..., 2] += env.toe_radius[0] + 0.5 * FOOT_CONTACT_CLEARANCE - front[:, 2].min()

    place_front_feet(far - 0.01)  # over the gap, at ground height
    assert not env.far_side_touch().any()
    place_front_feet(far + 0.05)
    assert env.far_side_touch().all()
    assert (env.toe_positions()[0, 2:, 0] < far).all()  # the rear feet are not past the edge
