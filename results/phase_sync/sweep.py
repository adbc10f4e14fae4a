"""Evaluate one leap program with the phase sync at several trigger phases, in one batched world.

Each phase is a program of the synchronised family; all run from the same perturbed starts as
``train.leap_search --evaluate`` (32 starts, seed 0, gap at 2 m, whole 4 s episodes), so the rows
compare with ``--evaluate FILE`` (the program without the sync) at the same starts::

    python results/phase_sync/sweep.py results/leap_search/wide/best.json --gap-size 0.7 \
        --phases 8 --json results/phase_sync/wide_0.7.json
"""

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
import warp as wp

from agile_newton.leap_program import with_phase_sync
from agile_newton.search.leap_runner import LeapRunner, summary
from agile_newton.search.program_file import load_leap
from train import leap_search


def main() -> None:
    """Command line: the program file, the gap size, the phases; writes the rows to ``--json``."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("program", type=Path)
    parser.add_argument("--gap-size", type=float, default=0.9)
    parser.add_argument("--phases", type=int, default=8, help="trigger phases, evenly over the cycle")
    parser.add_argument("--max-offset", type=float, default=1.5, help="sync_max_offset [Hz]")
    parser.add_argument("--starts", type=int, default=32)
    parser.add_argument("--json", type=Path, required=True)
    cli = parser.parse_args()
    wp.config.quiet = True
    torch.set_num_threads(1)
    start = time.perf_counter()
    gait, family, theta, _ = load_leap(cli.program)
    phases = np.linspace(0.0, 2.0 * math.pi, cli.phases, endpoint=False)
    family = dataclasses.replace(family, sync_max_offset=cli.max_offset)
    synced = [with_phase_sync(family, theta, float(p)) for p in phases]
    family = synced[0][0]
    programs = np.stack([t for _, t in synced])
    args = leap_search.Args(gap_size=cli.gap_size, evaluation_starts=cli.starts, family=family)
    args.validate()
    runner = LeapRunner(len(phases) * cli.starts, args, gait, family)
    layout = np.tile([[args.gap_start, args.gap_size]], (cli.starts, 1))
    result = runner.run(programs, layout, np.random.default_rng(args.seed), seed=args.seed, episode=True)
    rows = []
    for i, phase in enumerate(phases):
        s = summary(result, i)
        rows.append({"sync_phase": float(phase), **s})
        print(
            f"phase {phase:4.2f}: cleared {s['cleared_rate']:4.0%} crossed {s['crossed_rate']:4.0%} "
            f"fell in {s['fell_into_gap_rate']:4.0%} edge {s['edge_speed']:.2f} m/s  trigger phase "
            f"{s['trigger_phase_mean']:.2f} +- {s['trigger_phase_spread']:.2f}",
            flush=True,
        )
    out = {
        "program": str(cli.program),
        "gap_size": cli.gap_size,
        "starts": cli.starts,
        "sync_max_offset": cli.max_offset,
        "rows": rows,
        "env_steps": runner.env_steps,
        "wall_s": time.perf_counter() - start,
    }
    cli.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
