"""The env's step against its physics in two code revisions, timed in turn in one run.

Each revision (a git revision of this repository, exported with ``git archive``, or the working
tree) runs in a process of its own: it builds a :class:`~agile_newton.env.MentorEnv` of
``--num-envs`` envs (the plain PMTG, random actions in [-1, 1], as ``benchmarks.throughput`` steps
it) and a standing :class:`~agile_newton.sim.A1Sim` of the same size on flat ground, and steps
them when told. The processes take turns, one round of ``--steps-per-round`` policy steps each,
the order swapped every round, so that both see the same load of the machine. In a round each
policy step times, on the wall clock and in the process's CPU time (torch on one thread, Warp's
CPU kernels in the calling thread): the env's step, the standing robots' physics step and the
env's own physics step (:meth:`A1Sim.step` of the env's sim, in the states the actions lead to).

Prints one JSON object: per revision the step's and both physics steps' time per env-step [us]
(wall and CPU), ``env_over_physics`` (the standing physics' time over the env step's, what
``benchmarks.throughput`` reports as ``env_over_physics``), ``env_over_own_physics`` and the
env's work beside its own physics (``beyond_physics_us``); and the current revision's figures
over the baseline's.

Usage::

    python -m benchmarks.env_revisions --baseline 50618ec --num-envs 1024
    python -m benchmarks.env_revisions --baseline HEAD~3 --current HEAD --num-envs 256 --rounds 4
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KINDS = ("env", "standing", "own")
"""What a policy step of a round times: the env's step, the standing physics, the env's own physics."""


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the revision comparison."""

    baseline: str
    """Git revision of the code before (e.g. a commit)."""
    current: str | None = None
    """Git revision of the code after; none: the working tree."""
    num_envs: int = 1024
    """Envs of each revision's env and standing sim."""
    rounds: int = 6
    """Turns of each revision."""
    steps_per_round: int = 3
    """Policy steps of each kind timed per turn."""
    warmup_steps: int = 30
    """Untimed policy steps of each kind first (kernel loading, the graph's capture, the drop)."""
    seed: int = 0
    """Seed of the env and of the random actions."""
    json: Path | None = None
    """Also write the result to this file."""


def _export(revision: str, into: Path) -> Path:
    """The code of ``revision`` (its ``agile_newton``, ``kernels`` and ``scenes``) under ``into``."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", revision, "agile_newton", "kernels", "scenes"],
        check=True,
        capture_output=True,
    ).stdout
    into.mkdir(parents=True)
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


def _start(tree: Path, args: Args) -> subprocess.Popen:
    """A process that runs :func:`child` on the code of ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1")
    numbers = (args.num_envs, args.warmup_steps, args.seed)
    command = [sys.executable, __file__, "--child", *(str(n) for n in numbers)]
    return subprocess.Popen(
        command, cwd=tree, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1
    )


def _ask(process: subprocess.Popen, line: str) -> dict:
    process.stdin.write(line + "\n")
    while True:
        answer = process.stdout.readline()
        if not answer:
            raise RuntimeError(f"a benchmark process ended (exit code {process.wait()})")
        if answer.startswith("{"):  # the solver may print its warnings to stdout
            return json.loads(answer)


def child(num_envs: int, warmup_steps: int, seed: int) -> None:
    """The process of one revision: build, warm up, then time a round for each line of stdin."""
    import torch
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    torch.set_num_threads(1)
    from agile_newton.env import MentorEnv
    from agile_newton.sim import A1Sim

    env = MentorEnv(num_envs, seed=seed)
    env.reset(seed=seed)
    standing = A1Sim(num_envs)
    generator = torch.Generator().manual_seed(seed)

    def env_step():
        env.step(torch.rand(num_envs, env.action_dim, generator=generator) * 2.0 - 1.0)

    steps = dict(zip(KINDS, (env_step, standing.step, env.sim.step), strict=True))
    for _ in range(warmup_steps):
        for step in steps.values():
            step()
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        count = int(line)
        times = {f"{kind}_{clock}": 0.0 for kind in KINDS for clock in ("wall", "cpu")}
        for _ in range(count):
            for kind, step in steps.items():
                wall0, cpu0 = time.perf_counter(), time.process_time()
                step()
                wp.synchronize()
                times[f"{kind}_wall"] += time.perf_counter() - wall0
                times[f"{kind}_cpu"] += time.process_time() - cpu0
        print(json.dumps(times), flush=True)


def _figures(totals: dict[str, float], env_steps: int) -> dict[str, float]:
    us = {key: value / env_steps * 1e6 for key, value in totals.items()}
    figures = {f"{key}_us": value for key, value in us.items()}
    for clock in ("wall", "cpu"):
        suffix = "" if clock == "wall" else "_cpu"
        figures[f"env_over_physics{suffix}"] = us[f"standing_{clock}"] / us[f"env_{clock}"]
        figures[f"env_over_own_physics{suffix}"] = us[f"own_{clock}"] / us[f"env_{clock}"]
        figures[f"beyond_physics{suffix}_us"] = us[f"env_{clock}"] - us[f"own_{clock}"]
    return figures


def run(args: Args) -> dict:
    """Time both revisions in turn; the result dictionary."""
    if min(args.num_envs, args.rounds, args.steps_per_round) <= 0:
        raise ValueError("--num-envs, --rounds and --steps-per-round must be positive")
    with tempfile.TemporaryDirectory(prefix="env_revisions_") as tmp:
        trees = {"baseline": _export(args.baseline, Path(tmp) / "baseline")}
        trees["current"] = ROOT if args.current is None else _export(args.current, Path(tmp) / "current")
        processes = {name: _start(tree, args) for name, tree in trees.items()}
        try:
            for process in processes.values():
                process.stdin.flush()
            for name, process in processes.items():  # wait until both are built and warm
                while not process.stdout.readline().startswith('{"ready"'):
                    if process.poll() is not None:
                        raise RuntimeError(f"the {name} process ended (exit code {process.returncode})")
            totals = {name: {} for name in processes}
            order = list(processes)
            for turn in range(args.rounds):
                for name in order if turn % 2 == 0 else order[::-1]:
                    times = _ask(processes[name], str(args.steps_per_round))
                    for key, value in times.items():
                        totals[name][key] = totals[name].get(key, 0.0) + value
        finally:
            for process in processes.values():
                process.stdin.close()
                process.wait()
    env_steps = args.num_envs * args.rounds * args.steps_per_round
    revisions = {name: _figures(t, env_steps) for name, t in totals.items()}
    base, cur = revisions["baseline"], revisions["current"]
    return {
        "num_envs": args.num_envs,
        "baseline": args.baseline,
        "current": args.current or "working tree",
        "timed_steps": args.rounds * args.steps_per_round,
        "revisions": revisions,
        "env_step_speedup_cpu": base["env_cpu_us"] / cur["env_cpu_us"],
        "beyond_physics_speedup_cpu": base["beyond_physics_cpu_us"] / cur["beyond_physics_cpu_us"],
    }


def main(argv: list[str] | None = None) -> None:
    from benchmarks.cli import run_json_benchmark

    run_json_benchmark(Args, run, doc=__doc__, argv=argv)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:
        child(*(int(v) for v in sys.argv[2:5]))
    else:
        main()
