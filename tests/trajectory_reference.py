"""Recorded env trajectories that :mod:`tests.test_trajectory_reference` replays against the code.

Each case runs a small :class:`~agile_newton.env.MentorEnv` (4 envs of 2 members) for
:data:`STEPS` policy steps with random actions over its course's shipped leap program, with the
physics randomisation on, running starts near the gap, half the mentor observations dropped
(the leap reads the LiDAR's edges there) and short episodes, so that falls, time-outs and resets
happen; the hurdle case also replays stored starts. Every step's observations, rewards, endings,
joint state and step info are kept: a SHA-256 digest of each array's bytes (the bitwise check)
and, to keep the file small, the values of all but the LiDAR part of the observations and the
final observations, from which a failing check reports where the trajectories part.

The bits are those of the machine and the torch and Warp versions that recorded them
(:func:`machine`, kept in the file): another CPU may round a transcendental function or a matrix
product otherwise. Rewrite the reference (where a change is meant to change the trajectories, or on
another machine, at the revision before a change)::

    python -m tests.trajectory_reference
"""

from __future__ import annotations

import dataclasses
import hashlib
import platform
from pathlib import Path

import numpy as np
import torch
import warp as wp

from agile_newton.env import OBS_LAYOUT, MentorEnv
from agile_newton.search.program_file import prior_config
from agile_newton.task import PhysicsRandomization, make_task

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
STEPS = 90
"""Policy steps of a case."""
NUM_ENVS = 4
POPULATION = 2
PROGRAMS = {
    "gap": ROOT / "results" / "score_success" / "search_0.9_success" / "best.json",
    "hurdle": ROOT / "results" / "hurdle_jump" / "search_closed_more2" / "best.json",
}
"""The courses' shipped leap programs."""
ACTION_NOISE = (0.05, 0.05, 0.3, 1.0)
"""Std of each env's normal action noise around the zero action (the program): two envs run the
program, one stumbles, one acts at random (clipped to [-1, 1]) and falls."""
LIDAR = slice(*OBS_LAYOUT["lidar"])


def path(course: str) -> Path:
    """The reference file of ``course``."""
    return DATA / f"trajectory_{course}.npz"


def machine() -> str:
    """The machine and the libraries whose float code paths the bits are those of."""
    model = ""
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        lines = cpuinfo.read_text().splitlines()
        model = next((line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")), "")
    capability = torch.backends.cpu.get_cpu_capability()
    return f"{platform.machine()} {model} ({capability}), torch {torch.__version__}, warp {wp.__version__}"


def make_env(course: str) -> MentorEnv:
    """The case's env, reset."""
    task = dataclasses.replace(
        make_task("3", course),
        randomization=PhysicsRandomization(friction=(0.4, 1.0), trunk_mass=(-0.5, 1.0)),
        running_start=0.75,
        running_start_distance=(0.3, 1.0),
        training_episode_seconds=0.6,
        max_tilt=0.6,  # falls over sooner
        replay_starts=0.5 if course == "hurdle" else 0.0,
        replay_start_distance=0.65,  # before the program's trigger
    )
    pmtg = prior_config(PROGRAMS[course])
    env = MentorEnv(NUM_ENVS, population=POPULATION, task=task, seed=7, pmtg_config=pmtg)
    env.set_progress(0.5)  # half the mentor observations dropped
    env.reset(seed=7)
    return env


def _arrays(prefix: str, values: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
    return {f"{prefix}{name}": value.detach().cpu().numpy().copy() for name, value in values.items()}


def record(course: str, steps: int = STEPS) -> list[dict[str, np.ndarray]]:
    """Run the case of ``course``: per step (the reset's first), its named arrays."""
    env = make_env(course)
    generator = torch.Generator().manual_seed(11)
    noise = torch.tensor(ACTION_NOISE)[:, None]
    frames = [{"obs": env.obs.numpy().copy(), **_arrays("", {"q": env._q, "qd": env._qd})}]
    for _ in range(steps):
        action = (noise * torch.randn(NUM_ENVS, env.action_dim, generator=generator)).clamp(-1.0, 1.0)
        obs, reward, terminated, truncated, info = env.step(action)
        frame = _arrays("", {"obs": obs, "reward": reward, "terminated": terminated, "truncated": truncated})
        frame.update(_arrays("", {"q": env._q, "qd": env._qd}))
        frame.update(_arrays("info/", dict(info)))
        frames.append(frame)
    return frames


def digest(array: np.ndarray) -> bytes:
    """SHA-256 of an array's dtype, shape and bytes."""
    h = hashlib.sha256(f"{array.dtype.str}{array.shape}".encode())
    h.update(np.ascontiguousarray(array).tobytes())
    return h.digest()


def stored(frames: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """What the file keeps of ``frames``: per array name, the steps' digests (``name@sha256``) and
    values stacked over the steps (the first frame, the reset's, apart: ``name@reset``); of the
    observations the values without the LiDAR part, of ``final_obs`` only the digests."""
    out: dict[str, np.ndarray] = {}
    for name in frames[-1]:
        steps = [frame[name] for frame in frames[1:]]
        out[f"{name}@sha256"] = np.array([digest(a) for a in steps], dtype="S32")
        if name == "obs":
            out[name] = np.delete(np.stack(steps), np.arange(LIDAR.start, LIDAR.stop), axis=-1)
        elif name != "info/final_obs":
            out[name] = np.stack(steps)
    for name, array in frames[0].items():
        out[f"{name}@reset"] = array
    out["machine"] = np.array(machine())
    return out


def save(course: str, frames: list[dict[str, np.ndarray]]) -> None:
    """Write ``frames`` as the reference of ``course``."""
    DATA.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path(course), **stored(frames))


def load(course: str) -> dict[str, np.ndarray]:
    """The reference of ``course`` (:func:`stored`'s keys)."""
    with np.load(path(course)) as data:
        return {key: data[key] for key in data.files}


def main() -> None:
    for course in PROGRAMS:
        save(course, record(course))
        print(f"{path(course)}: {path(course).stat().st_size / 1024:.0f} KiB")


if __name__ == "__main__":
    main()
