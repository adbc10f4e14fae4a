"""Open-loop gait search: a batched cross-entropy search over gait programs of the PMTG action space.

A gait program (:attr:`agile_newton.pmtg.PMTGConfig.gait`, :data:`~agile_newton.pmtg.GAIT_DIM`
numbers in [-1, 1]) holds constant TG actions ``(f, I, h)`` and the hip and knee residuals of
the front and the rear legs as first-order Fourier series of the leg's phase. Each generation,
``--population`` programs run as the zero action, with no policy and no feedback, from rest on
the flat track (:mod:`agile_newton.flat_track`) for ``--seconds``, each from ``--starts``
perturbed starts (:class:`~agile_newton.search.starts.StartPerturbation`: joint-angle noise, a
push, a friction coefficient), all in one batched world
(:class:`~agile_newton.search.gait_runner.ProgramRunner`). A start scores its mean speed [m/s];
one that falls scores ``(distance - fall_cost) / seconds`` instead. A program's fitness is its
mean score over the starts, so a chaotic gait that runs from one exact start only scores low.
The cross-entropy method (:mod:`agile_newton.search.cem`; ``--algorithm cma`` for CMA-ES) keeps
the ``--elite-fraction`` best programs and draws the next generation from their mean and std;
the best program so far, by its mean fitness over every generation that ran it
(:class:`~agile_newton.search.algorithm.ProgramArchive`), is carried over unchanged and scored
again from the new starts. The search's state is saved after every generation
(:mod:`train.search_state`), and ``--resume`` goes on from it.

At the end the ``--final-candidates`` best distinct programs of the search are run again from
many more perturbed starts, and the fastest by that evaluation is written to ``OUT/best.json``
(with its PMTG settings, the search's options, env steps and wall time) beside
``OUT/generations.csv``. Train on it with ``--pmtg.leg-offsets`` and ``--pmtg.gait`` (the
numbers of ``best.json``'s ``"pmtg"``), or run it alone::

    python -m train.gait_search --out runs/gait
    python -m train.gait_search --out runs/gait --resume   # after a stop
    python -m train.gait_search --evaluate results/gait/best.json --json eval.json
    python -m train.gait_search --generations 2 --population 8 --starts 2 --out /tmp/gait

``--evaluate`` runs a program file as the zero action for ``--seconds`` (3 s) from rest over
``--evaluation-starts`` (10) perturbed starts, and reports ``mean_speed`` (over the starts,
acceleration included), ``peak_speed`` and ``upright`` (starts that did not fall before the
time ran out or the trunk reached the track end).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import tyro
import warp as wp

from agile_newton.errors import UserError
from agile_newton.pmtg import GAIT_DIM, GAIT_LAYOUT, PMTGConfig
from agile_newton.search.algorithm import ALGORITHMS, ProgramArchive, SearchAlgorithm, make_algorithm
from agile_newton.search.gait_runner import ProgramRunner
from agile_newton.search.program_file import load_program
from agile_newton.search.starts import PerturbedStarts, StartPerturbation
from train import checkpoint as ckpt
from train import search_state
from train.errors import INPUT_ERRORS, OutputError, exit_on_error

__all__ = [
    "Args",
    "PerturbedStarts",
    "ProgramArchive",
    "ProgramRunner",
    "StartPerturbation",
    "evaluate",
    "load_program",
    "main",
    "search",
]


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the gait search."""

    out: Path = Path("runs/gait")
    """Directory of ``best.json``, ``generations.csv`` and the search's state
    (``search_state.json``); one that holds a search already is refused without ``--resume``."""
    resume: bool = False
    """Go on with the search saved in ``--out`` (the same options) from its last finished
    generation; on a finished search, report its result and run nothing."""
    algorithm: Literal["cem", "cma"] = "cem"
    """Search algorithm: ``cem``, the cross-entropy method, or ``cma``, CMA-ES (the ``cma``
    library; its own population is ``--population`` - 1 beside the carried program)."""
    evaluate: Path | None = None
    """Evaluate this program file (a ``best.json``) instead of searching."""
    json: Path | None = None
    """Also write the evaluation (or the search's result) to this JSON file."""
    leg_offsets: tuple[float, float, float, float] = (0.0, 0.0, 0.5, 0.5)
    """Phase offsets of FR, FL, RR, RL [cycles] of the searched gait (a bound;
    ``0.5 0 0 0.5`` is the TG's trot)."""
    start: Path | None = None
    """Centre the first generation on this program file (a ``best.json``, whose leg offsets it
    takes) instead of on the zero program: a search that goes on from an earlier one."""
    population: int = 64
    """Programs per generation."""
    starts: int = 4
    """Perturbed starts per program and generation."""
    generations: int = 16
    """Generations of the search."""
    elite_fraction: float = 0.125
    """Fraction of each generation the next one is drawn around."""
    init_std: float = 0.5
    """Initial std of every number of the search distribution (programs are clipped to [-1, 1])."""
    min_std: float = 0.03
    """Floor of the search distribution's std."""
    seconds: float = 3.0
    """Duration of each run from rest [s]."""
    fall_cost: float = 1.0
    """Distance a fall costs [m]."""
    final_candidates: int = 8
    """Best distinct programs run again at the end, from ``population * starts / final_candidates``
    starts each."""
    evaluation_starts: int = 10
    """Perturbed starts of ``--evaluate``."""
    perturbation: StartPerturbation = StartPerturbation()
    """Perturbation of the starts."""
    device: str = "cpu"
    """Device: cpu or cuda:N."""
    seed: int = 0
    """Seed of the search and of the starts."""

    def validate(self) -> None:
        """Raise :class:`ValueError` for options that cannot work."""
        positive = ("population", "starts", "generations", "final_candidates", "evaluation_starts")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"--{name.replace('_', '-')} must be positive, got {getattr(self, name)}")
        if not 0.0 < self.elite_fraction <= 1.0:
            raise ValueError(f"--elite-fraction must be in (0, 1], got {self.elite_fraction}")
        if not self.seconds > 0.0 or self.init_std < 0.0 or self.min_std < 0.0 or self.fall_cost < 0.0:
            raise ValueError("--seconds must be positive and --init-std, --min-std, --fall-cost non-negative")
        if (self.population * self.starts) % self.final_candidates:
            raise ValueError(
                f"--final-candidates ({self.final_candidates}) must divide --population x --starts "
                f"({self.population * self.starts})"
            )
        lo, hi = self.perturbation.friction
        if not 0.0 < lo <= hi:
            raise ValueError(f"--perturbation.friction must be 0 < low <= high, got {lo} {hi}")
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"--algorithm must be one of {list(ALGORITHMS)}, got {self.algorithm!r}")
        if self.algorithm == "cma" and self.population < 3:
            raise ValueError(f"--algorithm cma needs a --population of at least 3, got {self.population}")


def _program_table(programs: np.ndarray, results: dict[str, np.ndarray], pmtg: PMTGConfig) -> str:
    """The programs with their evaluation, fastest first, TG constants in physical units."""
    from agile_newton.pmtg import PMTG

    tg = PMTG(len(programs), device=torch.device("cpu"), config=pmtg)
    f, amplitude, h = (v.numpy() for v in tg.tg_parameters(torch.as_tensor(programs, dtype=torch.float32)))
    lines = [
        f"{'rank':>4} {'score':>6} {'speed [m/s]':>11} {'peak':>5} {'upright':>8} "
        f"{'f [Hz]':>6} {'I':>5} {'h':>6}  residual series (front hip, knee; rear hip, knee)"
    ]
    order = np.argsort(-results["score"].mean(1))
    for rank, i in enumerate(order):
        upright = int((~results["fell"][i]).sum())
        series = " ".join(f"{v:+.2f}" for v in programs[i, 3:])
        lines.append(
            f"{rank:>4} {results['score'][i].mean():6.2f} {results['mean_speed'][i].mean():11.2f} "
            f"{results['peak_speed'][i].mean():5.2f} {upright:>3}/{results['fell'].shape[1]:<4} "
            f"{f[i]:6.2f} {amplitude[i]:5.2f} {h[i]:+6.2f}  {series}"
        )
    return "\n".join(lines)


def _algorithm(args: Args, start_program: PMTGConfig | None) -> SearchAlgorithm:
    """The algorithm of a new search: centred on the zero program, or on the start's (carried first)."""
    mean = np.zeros(GAIT_DIM) if start_program is None else np.asarray(start_program.gait, dtype=np.float64)
    return make_algorithm(
        args.algorithm,
        mean,
        np.full(GAIT_DIM, args.init_std),
        population=args.population,
        elite_count=max(1, round(args.elite_fraction * args.population)),
        min_std=args.min_std,
        rng=np.random.default_rng(args.seed),
        first=None if start_program is None else mean,
    )


def search(args: Args, *, on_generation=None) -> dict:
    """Run the search (with ``args.resume``, go on with the one saved in ``args.out``).

    Args:
        args: The options.
        on_generation: Called with the algorithm after each generation, once its state is saved.

    Returns:
        The result, also written to ``args.out`` (a finished search's saved one with ``args.resume``).
    """
    args.validate()
    options = search_state.options_of(args)
    defaults = search_state.options_of(type(args)())
    with search_state.hold(args.out, resume=args.resume, options=options, defaults=defaults) as saved:
        if saved is not None and saved.finished:
            print(f"{args.out}: the search is finished; its result is {args.out / 'best.json'}", flush=True)
            return saved.result
        return _search(args, options, saved, on_generation)


def _search(args: Args, options: dict, saved: search_state.Saved | None, on_generation) -> dict:
    start = time.perf_counter() - (0.0 if saved is None else saved.wall_s)
    start_program = None if args.start is None else load_program(args.start)
    leg_offsets = args.leg_offsets if start_program is None else start_program.leg_offsets
    pmtg = PMTGConfig(leg_offsets=leg_offsets)
    algorithm = _algorithm(args, start_program) if saved is None else saved.algorithm
    runner = ProgramRunner(args.population * args.starts, args, pmtg)
    runner.env_steps = 0 if saved is None else saved.env_steps
    rng = algorithm.rng  # the starts are drawn from the algorithm's generator too
    for generation in range(algorithm.generation, args.generations):
        programs = algorithm.ask()
        result = runner.run(programs, rng, seed=args.seed + generation)
        fitness = result["score"].mean(1)
        order = algorithm.tell(programs, fitness)
        elite = order[: algorithm.elite_count]
        row = {
            "generation": generation,
            "env_steps": runner.env_steps,
            "wall_s": time.perf_counter() - start,
            "best_fitness": float(fitness[order[0]]),
            "elite_fitness": float(fitness[elite].mean()),
            "mean_fitness": float(fitness.mean()),
            "best_speed": float(result["mean_speed"][order[0]].mean()),
            "best_upright": float((~result["fell"][order[0]]).mean()),
            "std": float(algorithm.std.mean()),
        }
        algorithm.rows.append(row)
        steps, wall = runner.env_steps, row["wall_s"]
        search_state.save(args.out, algorithm, options=options, env_steps=steps, wall_s=wall)
        print(
            f"gen {generation:3d}  best {row['best_fitness']:5.2f} (speed {row['best_speed']:.2f} m/s, "
            f"upright {row['best_upright']:.0%})  elite {row['elite_fitness']:5.2f}  "
            f"mean {row['mean_fitness']:5.2f}  std {row['std']:.3f}  {row['wall_s'] / 60:.1f} min",
            flush=True,
        )
        if on_generation is not None:
            on_generation(algorithm)
    candidates = algorithm.archive.distinct_best(args.final_candidates)
    final = runner.run(candidates, rng, seed=args.seed + args.generations)
    print(_program_table(candidates, final, pmtg), flush=True)
    best = int(np.argmax(final["score"].mean(1)))
    result = {
        "pmtg": {"leg_offsets": list(leg_offsets), "gait": [float(v) for v in candidates[best]]},
        "gait_layout": list(GAIT_LAYOUT),
        "final_starts": int(final["score"].shape[1]),
        "score": float(final["score"][best].mean()),
        "mean_speed": float(final["mean_speed"][best].mean()),
        "peak_speed": float(final["peak_speed"][best].mean()),
        "upright": int((~final["fell"][best]).sum()),
        "env_steps": runner.env_steps,
        "wall_s": time.perf_counter() - start,
        "search": options,
    }
    ckpt.save_json(result, args.out / "best.json")
    steps, wall = runner.env_steps, result["wall_s"]
    search_state.save(args.out, algorithm, options=options, env_steps=steps, wall_s=wall, finished=True)
    print(f"best program: {args.out / 'best.json'}", flush=True)
    return result


def evaluate(args: Args) -> dict:
    """Run the program file ``args.evaluate`` from ``args.evaluation_starts`` perturbed starts."""
    args.validate()
    pmtg = load_program(args.evaluate)
    runner = ProgramRunner(args.evaluation_starts, args, pmtg)
    rng = np.random.default_rng(args.seed)
    r = runner.run(np.asarray([pmtg.gait]), rng, seed=args.seed)
    return {
        "program": str(args.evaluate),
        "pmtg": {"leg_offsets": list(pmtg.leg_offsets), "gait": list(pmtg.gait)},
        "seconds": args.seconds,
        "starts": args.evaluation_starts,
        "mean_speed": float(r["mean_speed"].mean()),
        "peak_speed": float(r["peak_speed"].mean()),
        "upright": int((~r["fell"]).sum()),
        "mean_speed_by_start": r["mean_speed"][0].tolist(),
        "peak_speed_by_start": r["peak_speed"][0].tolist(),
        "fell_by_start": r["fell"][0].tolist(),
        "perturbation": dataclasses.asdict(args.perturbation),
    }


def main(argv: list[str] | None = None, *, on_generation=None) -> None:
    """Command line: search gait programs, or evaluate one (``--evaluate``); optionally write JSON.

    Ctrl-C (or a SIGTERM) stops a search after its last finished generation, whose state is saved,
    and prints the command line that resumes it (exit status 130). ``on_generation`` is
    :func:`search`'s.
    """
    args = tyro.cli(Args, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    torch.set_num_threads(1)
    resume = "train.gait_search" if args.evaluate is None else None
    with exit_on_error(catch=(*INPUT_ERRORS, UserError), resume=resume, argv=argv):
        if args.evaluate is None:
            result = search(args, on_generation=on_generation)
        else:
            result = evaluate(args)
            print(
                f"{args.evaluate}: mean speed {result['mean_speed']:.2f} m/s, "
                f"peak {result['peak_speed']:.2f} m/s, upright {result['upright']} of {result['starts']} "
                f"({args.seconds:g} s from rest)",
                flush=True,
            )
    if args.json is not None:
        with exit_on_error(catch=INPUT_ERRORS):
            try:
                ckpt.save_json(result, args.json)
            except OSError as exc:
                raise OutputError(f"cannot write {args.json}: {exc.strerror or exc}") from None


if __name__ == "__main__":
    sys.exit(main())
