"""Where a program's toes meet the hurdle: on its top, or against its wall, by the episode's outcome.

Runs ``train.leap_search --evaluate``'s episodes (the same options) and records the toe spheres'
centres in every policy step. A toe over the hurdle's wall (its 0.1 m along x, widened by the toe
radius) stands on the top when its centre is within 3 cm under the top plus the radius (and no
higher than 5 mm above that), and is against the wall when lower.

    python results/frequency_range/hurdle_toes.py --evaluate PROGRAM --course hurdle --gap-size 0.45 ...
"""

import dataclasses
import sys

import numpy as np
import tyro

from agile_newton.course import HURDLE_THICKNESS
from agile_newton.rotation import transform_points
from train import leap_search as ls


def main() -> None:
    """Run the episodes and print the shares."""
    args = tyro.cli(ls.Args)
    gait, family, theta, _ = ls.load_leap(args.evaluate)
    gait, theta = ls._with_range_options(args, gait, family, theta)
    family, theta = ls._with_sync_options(args, family, theta)
    args = dataclasses.replace(args, family=family)
    runner = ls.LeapRunner(args.evaluation_starts, args, gait, family)
    env = runner.env
    feet = []
    step = env.step

    def recording_step(action):
        out = step(action)
        toes = transform_points(env._body_q[:, env._foot_body], env._foot_offset)
        feet.append(toes[..., [0, 2]].clone().numpy())
        return out

    env.step = recording_step
    layout = ls._layouts(args, args.evaluation_starts, np.random.default_rng([args.seed, 1]), evaluation=True)
    r = runner.run(theta[None], layout, np.random.default_rng(args.seed), seed=args.seed, episode=True)
    toes = np.stack(feet, 1)  # (E, T, 4, 2): x, z
    radius = float(env._foot_radius.max())
    top = float(env._hurdle_height.max()) + radius
    centre = layout[:, 0] + layout[:, 1] / 2
    over = np.abs(toes[..., 0] - centre[:, None, None]) < HURDLE_THICKNESS / 2 + radius
    on_top = (over & (toes[..., 1] < top + 0.005) & (toes[..., 1] > top - 0.03)).any(1)  # (E, 4)
    on_wall = (over & (toes[..., 1] <= top - 0.03)).any(1)
    cleared, fell = r["cleared"][0], r["fell"][0]
    nose_down = fell & (r["fall_pitch"][0] > 0.5)
    groups = {"cleared": cleared, "fell nose down": nose_down, "the others": ~cleared & ~nose_down}
    print(f"{args.evaluate}: {len(layout)} episodes; share of episodes in which each toe (FR FL RR RL) ...")
    for name, chosen in groups.items():
        if chosen.any():
            print(
                f"  {name} ({int(chosen.sum())}): stands on the top {on_top[chosen].mean(0).round(2)}, "
                f"is against the wall {on_wall[chosen].mean(0).round(2)}"
            )


if __name__ == "__main__":
    sys.exit(main())
