"""How a leap program lands after the hurdle, and how it falls: its episodes recorded step by step.

Usage: ``PYTHONPATH=. python results/hurdle_jump/diagnose.py PROGRAM [STARTS]``: the program's
``--evaluate`` episodes (random hurdle positions U(2, 3) m, evaluation seed 0, unperturbed starts,
the LiDAR's edge). For the successes, the forward falls (over, not into the gap, the pitch nose
down above the roll at the fall, as ``--evaluate`` counts them) and all the failures it prints the
means of: the trunk's peak height over the gap; the share that touch the hurdle's top with a front
and with a rear toe; the trunk at the landing (the first step a front toe touches the ground past
the far edge): time after the trigger, height, pitch (positive nose down), forward speed and
distance past the far edge; the forward speed when a rear toe lands; the trunk's lowest height in
the 0.3 s after the landing; and when the episode ended.
"""

import sys
from pathlib import Path

import numpy as np
import torch
import warp as wp

from agile_newton.course import HURDLE_HEIGHT
from agile_newton.feet import far_side_contacts, foot_contacts, surface_height
from agile_newton.search.starts import StartPerturbation
from train import leap_search

UNPERTURBED = StartPerturbation(joint_noise=0.0, push_speed=0.0, yaw_rate=0.0, friction=(0.5, 0.5))
FIGURES = (
    ("peak_z", "trunk peak over the gap [m]"),
    ("front_hurdle", "a front toe on the hurdle's top [share]"),
    ("rear_hurdle", "a rear toe on the hurdle's top [share]"),
    ("land_t", "landing after the trigger [s]"),
    ("land_z", "trunk height at the landing [m]"),
    ("land_pitch", "trunk pitch at the landing [rad]"),
    ("land_vx", "forward speed at the landing [m/s]"),
    ("land_x", "trunk past the far edge at the landing [m]"),
    ("rear_vx", "forward speed when a rear toe lands [m/s]"),
    ("low_z", "lowest trunk height 0.3 s after the landing [m]"),
    ("end_t", "episode end after the landing [s]"),
)


def record(program: Path, starts: int) -> dict[str, np.ndarray]:
    """Run the episodes; per step ``(T, E)`` trunk x, z, pitch, forward speed, far-side and hurdle touches."""
    args = leap_search.Args(
        evaluate=program,
        course="hurdle",
        gap_size=0.45,
        gap_start_range=(2.0, 3.0),
        lidar_edge=True,
        perturbation=UNPERTURBED,
        evaluation_starts=starts,
    )
    episodes = leap_search.prepare_evaluation(args)
    env = episodes.runner.env
    gap_start = torch.as_tensor(episodes.layout[:, :1], dtype=torch.float32)
    gap_size = torch.as_tensor(episodes.layout[:, 1:], dtype=torch.float32)
    frames = []

    def record_step(env, info, alive, done):  # after an auto-reset: the last step of an episode is cut
        q, qd = env._q, env._qd
        x, y, z, w = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
        pitch = torch.asin((2.0 * (w * y - z * x)).clamp(-1.0, 1.0))
        toes, radius = env.toe_positions(), env.toe_radius
        touch = far_side_contacts(toes, radius, gap_start=gap_start, gap_size=gap_size)
        shape = dict(gap_start=gap_start, gap_size=gap_size, hurdle_height=HURDLE_HEIGHT)
        on_hurdle = foot_contacts(toes, radius, **shape) & (surface_height(toes[..., 0], **shape) > 0.0)
        pairs = (on_hurdle[:, :2].any(1), on_hurdle[:, 2:].any(1))
        frames.append(torch.stack((q[:, 0], q[:, 2], pitch, qd[:, 0], *touch.T, *pairs, done)))

    episodes.runner.observers.append(record_step)
    result = episodes.run()
    data = torch.stack(frames).numpy()  # (T, 11, E)
    keys = ("x", "z", "pitch", "vx", "fr", "fl", "rr", "rl", "front_hurdle", "rear_hurdle", "done")
    return {
        **{key: data[:, i] for i, key in enumerate(keys)},
        "far": episodes.layout.sum(1),
        "gap_start": episodes.layout[:, 0],
        "trigger": result["triggered"][0],
        "success": result["success"][0],
        "forward_fall": result["fell"][0]
        & ~result["fell_into_gap"][0]
        & (result["fall_pitch"][0] > np.abs(result["fall_roll"][0])),
        "trigger_distance": float(episodes.args.family.decode(episodes.theta)["trigger_distance"]),
        "dt": env.dt,
    }


def figures(run: dict, e: int) -> dict[str, float]:
    """The figures of env ``e``'s first episode (NaN where it did not land)."""
    done = np.nonzero(run["done"][:, e])[0]
    end = done[0] - 1 if len(done) else len(run["x"]) - 1
    t = slice(0, end + 1)
    x, z, dt = run["x"][t, e], run["z"][t, e], run["dt"]
    over = (x > run["gap_start"][e] - 0.2) & (x < run["far"][e] + 0.2)
    out = dict.fromkeys((key for key, _ in FIGURES), np.nan)
    out["peak_z"] = z[over].max() if over.any() else np.nan
    out["front_hurdle"] = float(run["front_hurdle"][t, e].any())
    out["rear_hurdle"] = float(run["rear_hurdle"][t, e].any())
    trigger = np.nonzero(x >= run["gap_start"][e] - run["trigger_distance"])[0]
    front = np.nonzero((run["fr"][t, e] > 0) | (run["fl"][t, e] > 0))[0]
    if not len(trigger) or not len(front):
        return out
    land = front[0]
    rear = np.nonzero((run["rr"][land : end + 1, e] > 0) | (run["rl"][land : end + 1, e] > 0))[0]
    out.update(
        land_t=(land - trigger[0]) * dt,
        land_z=z[land],
        land_pitch=run["pitch"][land, e],
        land_vx=run["vx"][land, e],
        land_x=x[land] - run["far"][e],
        rear_vx=run["vx"][land + rear[0], e] if len(rear) else np.nan,
        low_z=z[land : land + round(0.3 / dt)].min(),
        end_t=(end - land) * dt,
    )
    return out


def main() -> None:
    """Print the figures of the successes, the forward falls and all the failures."""
    wp.config.quiet = True
    torch.set_num_threads(1)
    starts = int(sys.argv[2]) if len(sys.argv) > 2 else 64
    run = record(Path(sys.argv[1]), starts)
    rows = [figures(run, e) for e in range(starts)]
    groups = {"success": run["success"], "forward fall": run["forward_fall"], "failure": ~run["success"]}
    print(f"{'':48s}" + "".join(f"{f'{name} ({mask.sum()})':>20s}" for name, mask in groups.items()))
    for key, label in FIGURES:
        means = [np.nanmean([rows[e][key] for e in np.nonzero(mask)[0]]) for mask in groups.values()]
        print(f"{label:48s}" + "".join(f"{m:20.3f}" for m in means))


if __name__ == "__main__":
    main()
