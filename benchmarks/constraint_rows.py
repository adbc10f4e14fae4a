"""How many constraint rows and contacts MuJoCo Warp needs per world in the crashes at the gap.

MuJoCo Warp reserves ``SimConfig.njmax`` constraint rows per world and ``nconmax x num_envs``
contacts for all worlds; a world that needs more loses the rest
(:attr:`agile_newton.sim.A1Sim.overflow`). The most rows come in crashes, when the trunk, the
hips and the thighs touch the ground or the gap's walls along with the feet. This runs the
stage-1 course (the gap at 2 m, ``--gap-size`` wide) in :class:`agile_newton.env.MentorEnv`
with the gait program ``--gait`` as the zero action, and buffers far larger than any world
needs (``--njmax``, ``--nconmax``), so that nothing is left out and every count is the one a
world asks for. Each env runs the gait until its trunk gets within a random distance of the
near edge, then one of two kinds of actions:

* ``random``: its own constant action, normal with std ``--std`` and clipped to the action
  bounds, for ``--hold`` policy steps (a uniform draw), then the zero action again;
* ``dive`` (``--dive-fraction`` of the envs): the gait program off, a leap of a random length
  (legs extended, no swing) and then, until the episode ends, a nose-down tuck (front legs
  folded under the trunk, rear legs extended), so that the trunk, the front hips and the
  thighs hit the far wall or the far edge of the gap (:func:`dive_actions`).

Every episode that ends (the task's terminations, or none with ``--terminations none``) starts
over with new draws. After every physics step it reads, per world, MuJoCo Warp's constraint
count (``Data.nefc``) and contact count (the contacts of ``Data.contact`` of that world), and
which robot bodies touch the far ground box; per policy step it keeps each world's peak. It
prints, per kind of action, the maximum and percentiles over world-steps of rows and
contacts, how many worlds needed more rows than ``--old-njmax``, and the capacities it
suggests (the worst case times ``--margin``, rounded up to ``--round-to``)::

    python -m benchmarks.constraint_rows --num-envs 512 --json rows.json
    python -m benchmarks.constraint_rows --num-envs 16 --steps 60 --terminations task
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import tyro
import warp as wp

TRUNK_BODY, HIP_BODIES, THIGH_BODIES = 0, (1, 4, 7, 10), (2, 5, 8, 11)
"""Local body indices of one A1 (``A1Sim.bodies_per_env`` = 13): trunk, hips, thighs."""
PERCENTILES = (50.0, 90.0, 99.0, 99.9, 99.99)
"""Percentiles over world-steps that the tables report."""


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the constraint-row benchmark."""

    num_envs: int = 512
    """Envs of the world (one training worker of 4 members x 128 envs)."""
    steps: int = 400
    """Policy steps per termination mode (4 s, the stage-1 episode length)."""
    gap_size: float = 0.7
    """Gap size [m]; the gap starts at 2 m as in stage 1."""
    gait: Path = Path("results/gait/best.json")
    """Gait program (``train.gait_search``'s ``best.json``) run as the zero action."""
    std: float = 0.6
    """Standard deviation of the random constant actions (before clipping to [-1, 1])."""
    hold: tuple[int, int] = (5, 40)
    """Range of policy steps a random constant action is held (uniform, both ends included)."""
    trigger: tuple[float, float] = (0.0, 0.4)
    """Range of the trunk's distance before the near edge at which the action starts [m]."""
    dive_fraction: float = 0.25
    """Share of the envs that dive instead of holding a random action."""
    leap: tuple[int, int] = (0, 12)
    """Range of policy steps of a dive's leap before its tuck (uniform, both ends included)."""
    terminations: tuple[Literal["task", "none"], ...] = ("task", "none")
    """Termination modes to run, one after the other: ``task``, the stage-1 task's falls as in
    training; ``none``, no fall ends an episode, so a crash goes on down the far wall (the gap
    has no floor) or on the ground until the 4 s time limit."""
    njmax: int = 1024
    """Constraint rows per world reserved for the measurement (more than any world needs)."""
    nconmax: int = 256
    """Contacts per world reserved for the measurement."""
    old_njmax: int = 128
    """Row capacity to count the worlds that would have overflowed against."""
    margin: float = 1.5
    """Safety factor on the worst case for the suggested capacities."""
    round_to: int = 32
    """Suggested capacities are rounded up to a multiple of this."""
    seed: int = 0
    """Seed of the draws and of the env."""
    device: str = "cpu"
    """Warp device, e.g. ``cpu`` or ``cuda:0``."""
    json: Path | None = None
    """Also write the results to this JSON file."""


@wp.kernel
def _count_contacts_kernel(
    nacon: wp.array[int],
    contact_world: wp.array[int],
    counts: wp.array[int],
):
    """Count MuJoCo Warp's contacts per world (its contact buffer is shared by all worlds)."""
    i = wp.tid()
    if i < nacon[0]:
        wp.atomic_add(counts, contact_world[i], 1)


@wp.kernel
def _far_touch_kernel(
    count: wp.array[wp.int32],
    shape0: wp.array[wp.int32],
    shape1: wp.array[wp.int32],
    shape_body: wp.array[wp.int32],
    shape_world: wp.array[wp.int32],
    far_shape_local: int,
    shapes_per_world: int,
    bodies_per_world: int,
    far_bodies: wp.array[wp.int32],
):
    """OR into ``far_bodies[world]`` a bit per robot body with a contact against the far box."""
    i = wp.tid()
    if i >= count[0]:
        return
    a = shape0[i]
    b = shape1[i]
    robot = a
    course = b
    if shape_body[a] < 0:
        robot = b
        course = a
    if shape_body[robot] < 0 or shape_body[course] >= 0:
        return
    if course % shapes_per_world != far_shape_local:
        return
    world = shape_world[robot]
    wp.atomic_or(far_bodies, world, 1 << (shape_body[robot] % bodies_per_world))


@wp.kernel
def _peak_kernel(
    nefc: wp.array[int],
    counts: wp.array[int],
    rows_peak: wp.array[int],
    contacts_peak: wp.array[int],
):
    world = wp.tid()
    rows_peak[world] = wp.max(rows_peak[world], nefc[world])
    contacts_peak[world] = wp.max(contacts_peak[world], counts[world])


@wp.kernel
def _total_peak_kernel(
    nacon: wp.array[int],
    rigid_contact_count: wp.array[wp.int32],
    peaks: wp.array[int],
):
    peaks[0] = wp.max(peaks[0], nacon[0])
    peaks[1] = wp.max(peaks[1], int(rigid_contact_count[0]))


class _Probe:
    """Per-world peaks of the solver's counts over the physics steps of one policy step."""

    def __init__(self, sim):
        self.sim = sim
        n, dev = sim.num_envs, sim.device
        self.counts = wp.zeros(n, dtype=int, device=dev)
        self.rows = wp.zeros(n, dtype=int, device=dev)
        self.contacts = wp.zeros(n, dtype=int, device=dev)
        self.far = wp.zeros(n, dtype=wp.int32, device=dev)
        self.totals = wp.zeros(2, dtype=int, device=dev)
        self._step = sim.newton_step
        sim.newton_step = self.newton_step
        self._shapes_per_world = sim.model.shape_count // n
        self._far_local = sim.course_shape_ids[1]  # "before", then "after"

    def newton_step(self) -> None:
        self._step()
        sim, d, contacts = self.sim, self.sim.solver.mjw_data, self.sim.contacts
        self.counts.zero_()
        wp.launch(
            _count_contacts_kernel,
            dim=d.naconmax,
            inputs=[d.nacon, d.contact.worldid],
            outputs=[self.counts],
            device=sim.device,
        )
        wp.launch(
            _far_touch_kernel,
            dim=contacts.rigid_contact_max,
            inputs=[
                contacts.rigid_contact_count,
                contacts.rigid_contact_shape0,
                contacts.rigid_contact_shape1,
                sim.model.shape_body,
                sim.model.shape_world,
                self._far_local,
                self._shapes_per_world,
                sim.bodies_per_env,
            ],
            outputs=[self.far],
            device=sim.device,
        )
        wp.launch(
            _peak_kernel,
            dim=sim.num_envs,
            inputs=[d.nefc, self.counts],
            outputs=[self.rows, self.contacts],
            device=sim.device,
        )
        wp.launch(
            _total_peak_kernel,
            dim=1,
            inputs=[d.nacon, contacts.rigid_contact_count],
            outputs=[self.totals],
            device=sim.device,
        )

    def take(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The peaks since the last call, ``(rows, contacts, far-box body bits)`` per world; then cleared."""
        out = self.rows.numpy().copy(), self.contacts.numpy().copy(), self.far.numpy().copy()
        for a in (self.rows, self.contacts, self.far):
            a.zero_()
        return out


def dive_actions(action_dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The leap and the tuck of a dive (policy actions; the gait program is off while diving).

    The leap: no swing (amplitude action -1), legs extended (height +1, knee residuals +1). The
    tuck: no swing, front hips forward and front knees folded (the front drops onto the hips and
    thighs), rear hips back and rear knees extended (the rear pushes the trunk forward and
    nose-down).
    """
    leap = torch.zeros(action_dim)
    leap[1], leap[2] = -1.0, 1.0
    tuck = torch.zeros(action_dim)
    tuck[1] = -1.0
    for leg in range(4):
        hip, knee = 3 + 3 * leg + 1, 3 + 3 * leg + 2
        front = leg < 2
        leap[knee] = 1.0
        tuck[hip], tuck[knee] = (-1.0, -1.0) if front else (1.0, 1.0)
    return leap, tuck


def _percentiles(values: np.ndarray) -> dict[str, float]:
    if values.size == 0:
        return {}
    out = {f"p{p:g}": float(np.percentile(values, p)) for p in PERCENTILES}
    out["max"] = int(values.max())
    return out


def run_mode(args: Args, termination: str) -> dict:
    """Run one termination mode; the per-kind tables of rows, contacts and far-wall hits."""
    from agile_newton.env import MentorEnv
    from agile_newton.pmtg import ACTION_DIM
    from agile_newton.search.program_file import load_program
    from agile_newton.sim import SimConfig
    from agile_newton.task import UniformCurriculum, fixed, make_task

    task = dataclasses.replace(
        make_task("1"), gap_size=UniformCurriculum(low=args.gap_size, high=fixed(args.gap_size))
    )
    if termination == "none":
        task = dataclasses.replace(task, max_tilt=math.inf, min_height=-math.inf, fall_height=-math.inf)
    pmtg = load_program(args.gait)
    n = args.num_envs
    env = MentorEnv(
        n,
        task=task,
        device=args.device,
        seed=args.seed,
        sim_config=SimConfig(njmax=args.njmax, nconmax=args.nconmax, graph=False),
        pmtg_config=pmtg,
    )
    probe = _Probe(env.sim)
    dev = env.device
    gen = torch.Generator(device=dev).manual_seed(args.seed)
    dive = torch.arange(n, device=dev) >= n - round(args.dive_fraction * n)
    leap_action, tuck_action = (a.to(dev) for a in dive_actions(ACTION_DIM))
    gait = env.pmtg.gait.clone()
    gap_start = wp.to_torch(env.course.gap_start)

    trigger = torch.zeros(n, device=dev)
    hold = torch.zeros(n, dtype=torch.long, device=dev)
    leap = torch.zeros(n, dtype=torch.long, device=dev)
    action = torch.zeros(n, ACTION_DIM, device=dev)
    acting = torch.zeros(n, dtype=torch.bool, device=dev)
    triggered = torch.zeros(n, dtype=torch.bool, device=dev)
    held = torch.zeros(n, dtype=torch.long, device=dev)

    def draw(mask: torch.Tensor) -> None:
        lo, hi = args.trigger
        trigger[mask] = (lo + (hi - lo) * torch.rand(n, generator=gen, device=dev))[mask]
        hold[mask] = torch.randint(args.hold[0], args.hold[1] + 1, (n,), generator=gen, device=dev)[mask]
        leap[mask] = torch.randint(args.leap[0], args.leap[1] + 1, (n,), generator=gen, device=dev)[mask]
        a = (args.std * torch.randn(n, ACTION_DIM, generator=gen, device=dev)).clamp(-1.0, 1.0)
        action[mask] = a[mask]
        acting[mask], triggered[mask], held[mask] = False, False, 0

    draw(torch.ones(n, dtype=torch.bool, device=dev))
    env.reset(seed=args.seed)
    rows, contacts, far, phase = [], [], [], []
    outcomes = {
        key: torch.zeros(n, dtype=torch.long, device=dev)
        for key in ("episodes", "fell_into_gap", "fell_over", "success", "overflow")
    }
    start = time.perf_counter()
    for _ in range(args.steps):
        dive_now = torch.where((held < leap)[:, None], leap_action, tuck_action)
        act = torch.where(dive[:, None], dive_now, action)
        act = torch.where(acting[:, None], act, torch.zeros_like(act))
        env.pmtg.gait.copy_(torch.where((dive & acting)[:, None], torch.zeros_like(gait), gait))
        _, _, terminated, truncated, info = env.step(act)
        r, c, f = probe.take()
        rows.append(r)
        contacts.append(c)
        far.append(f)
        phase.append(acting.cpu().numpy().copy())
        done = terminated | truncated
        outcomes["episodes"] += done
        for key in ("fell_into_gap", "fell_over", "success", "overflow"):
            outcomes[key] += done & info[key]
        held += acting
        acting = acting & (dive | (held < hold))
        arrive = ~triggered & (info["trunk_x"] >= gap_start - trigger)
        acting = acting | arrive
        triggered = triggered | arrive
        draw(done)
    wall_s = time.perf_counter() - start
    rows, contacts, far = np.stack(rows), np.stack(contacts), np.stack(far)  # (steps, envs)
    acted = np.stack(phase)
    kinds = {"random": ~dive.cpu().numpy(), "dive": dive.cpu().numpy()}
    hip_bits = sum(1 << b for b in HIP_BODIES)
    thigh_bits = sum(1 << b for b in THIGH_BODIES)
    crash = ((far & (1 << TRUNK_BODY)) != 0) & ((far & hip_bits) != 0) & ((far & thigh_bits) != 0)
    result = {
        "termination": termination,
        "env_steps": n * args.steps,
        "wall_s": wall_s,
        "naconmax": env.sim.solver.mjw_data.naconmax,
        "rigid_contact_max": env.sim.contacts.rigid_contact_max,
        "total_contacts_max": int(probe.totals.numpy()[0]),
        "pipeline_contacts_max": int(probe.totals.numpy()[1]),
        "kinds": {},
    }
    for kind, envs in kinds.items():
        if not envs.any():
            continue
        r, c = rows[:, envs], contacts[:, envs]
        result["kinds"][kind] = {
            "envs": int(envs.sum()),
            "rows": _percentiles(r),
            "contacts": _percentiles(c),
            "rows_acting": _percentiles(r[acted[:, envs]]),
            "worlds_over_old_njmax": int((r > args.old_njmax).any(axis=0).sum()),
            "world_steps_over_old_njmax": int((r > args.old_njmax).sum()),
            "worlds_trunk_hip_thigh_on_far_box": int(crash[:, envs].any(axis=0).sum()),
            "rows_max_trunk_hip_thigh_on_far_box": int(r[crash[:, envs]].max())
            if crash[:, envs].any()
            else 0,
            "outcomes": {
                key: int(value[torch.as_tensor(envs, device=dev)].sum()) for key, value in outcomes.items()
            },
        }
    return result


def _round_up(value: float, to: int) -> int:
    return int(math.ceil(value / to) * to)


def run(args: Args) -> dict:
    """Every termination mode, and the capacities the worst case suggests."""
    torch.set_num_threads(1)
    modes = [run_mode(args, t) for t in args.terminations]
    worst_rows = max(k["rows"]["max"] for m in modes for k in m["kinds"].values())
    worst_contacts = max(k["contacts"]["max"] for m in modes for k in m["kinds"].values())
    return {
        "num_envs": args.num_envs,
        "steps": args.steps,
        "gap_size": args.gap_size,
        "gait": str(args.gait),
        "std": args.std,
        "hold": list(args.hold),
        "trigger": list(args.trigger),
        "dive_fraction": args.dive_fraction,
        "leap": list(args.leap),
        "njmax": args.njmax,
        "nconmax": args.nconmax,
        "old_njmax": args.old_njmax,
        "seed": args.seed,
        "modes": modes,
        "worst_rows": worst_rows,
        "worst_contacts": worst_contacts,
        "margin": args.margin,
        "suggested_njmax": _round_up(args.margin * worst_rows, args.round_to),
        "suggested_nconmax": _round_up(args.margin * worst_contacts, args.round_to),
        "env_steps": sum(m["env_steps"] for m in modes),
        "wall_s": sum(m["wall_s"] for m in modes),
    }


def _print(result: dict) -> None:
    cols = [f"p{p:g}" for p in PERCENTILES] + ["max"]
    for m in result["modes"]:
        print(
            f"terminations {m['termination']}: {m['env_steps']} env-steps in {m['wall_s']:.0f} s; "
            f"all worlds' contacts at most {m['total_contacts_max']} of {m['naconmax']}"
        )
        print(
            f"{'':>16}"
            + "".join(f"{c:>8}" for c in cols)
            + f"{'>' + str(result['old_njmax']):>8}{'far hit':>9}"
        )
        for kind, k in m["kinds"].items():
            for what in ("rows", "contacts"):
                extra = (
                    f"{k['worlds_over_old_njmax']:8d}{k['worlds_trunk_hip_thigh_on_far_box']:9d}"
                    if what == "rows"
                    else ""
                )
                print(f"{kind + ' ' + what:>16}" + "".join(f"{k[what][c]:8.0f}" for c in cols) + extra)
    print(
        f"worst case: {result['worst_rows']} rows, {result['worst_contacts']} contacts per world; "
        f"x{result['margin']:g}: njmax {result['suggested_njmax']}, nconmax {result['suggested_nconmax']}"
    )


def main(argv: list[str] | None = None) -> None:
    args = tyro.cli(Args, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    result = run(args)
    _print(result)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
