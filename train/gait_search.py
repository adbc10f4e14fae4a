"""Open-loop gait search: a batched cross-entropy search over gait programs of the PMTG action space.

A gait program (:attr:`agile_newton.pmtg.PMTGConfig.gait`, :data:`~agile_newton.pmtg.GAIT_DIM`
numbers in [-1, 1]) holds constant TG actions ``(f, I, h)`` and the hip and knee residuals of
the front and the rear legs as first-order Fourier series of the leg's phase. Each generation,
``--population`` programs run as the zero action, with no policy and no feedback, from rest on
the flat track (:mod:`train.flat_track`) for ``--seconds``, each from ``--starts`` perturbed
starts (:class:`StartPerturbation`: joint-angle noise, a push, a friction coefficient), all in
one batched world. A start scores its mean speed [m/s]; one that falls scores ``(distance -
fall_cost) / seconds`` instead. A program's fitness is its mean score over the starts, so a
chaotic gait that runs from one exact start only scores low. The cross-entropy method keeps the
``--elite-fraction`` best programs and draws the next generation from their mean and std; the
best program so far, by its mean fitness over every generation that ran it
(:class:`ProgramArchive`), is carried over unchanged and scored again from the new starts.

At the end the ``--final-candidates`` best distinct programs of the search are run again from
many more perturbed starts, and the fastest by that evaluation is written to ``OUT/best.json``
(with its PMTG settings, the search's options, env steps and wall time) beside
``OUT/generations.csv``. Train on it with ``--pmtg.leg-offsets`` and ``--pmtg.gait`` (the
numbers of ``best.json``'s ``"pmtg"``), or run it alone::

    python -m train.gait_search --out results/gait
    python -m train.gait_search --evaluate results/gait/best.json --json eval.json
    python -m train.gait_search --generations 2 --population 8 --starts 2 --out /tmp/gait

``--evaluate`` runs a program file as the zero action for ``--seconds`` (3 s) from rest over
``--evaluation-starts`` (10) perturbed starts, and reports ``mean_speed`` (over the starts,
acceleration included), ``peak_speed`` and ``upright`` (starts that did not fall before the
time ran out or the trunk reached the track end).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
import tyro
import warp as wp

from agile_newton.pmtg import GAIT_DIM, GAIT_LAYOUT, PMTGConfig
from train import checkpoint as ckpt
from train.errors import INPUT_ERRORS, OutputError, exit_on_error
from train.flat_track import flat_task, speeds


@dataclasses.dataclass(frozen=True, kw_only=True)
class StartPerturbation:
    """How each start of a program differs from the standing start at rest (uniform draws)."""

    joint_noise: float = 0.05
    """Largest offset of each motor angle from the standing pose [rad]."""
    push_speed: float = 0.3
    """Largest initial trunk velocity along each horizontal axis [m/s]."""
    yaw_rate: float = 0.3
    """Largest initial yaw rate [rad/s]."""
    friction: tuple[float, float] = (0.4, 0.6)
    """Range of the friction coefficient of every shape of the start's world [-]."""


class PerturbedStarts:
    """Draws a :class:`StartPerturbation` start into every env of a ``MentorEnv``.

    A start sets the joint angles and velocities the env's resets restore, and the friction of
    every shape of its world.

    Args:
        env: The env whose resets take the starts.
        perturbation: How a start differs from the standing start at rest.
    """

    def __init__(self, env, perturbation: StartPerturbation):
        sim = env.sim
        self.env = env
        self.perturbation = perturbation
        self._initial_q = wp.to_torch(sim.initial_q)
        self._initial_qd = wp.to_torch(sim.initial_qd)
        self._standing_q = self._initial_q.clone()
        self._mu = wp.to_torch(sim.model.shape_material_mu)
        world = wp.to_torch(sim.model.shape_world).long()
        self._shape_world = world.clamp(min=0)
        self._world_shapes = world >= 0

    def draw(self, rng: np.random.Generator) -> None:
        """Draw a new perturbed start for every env (takes effect at the next reset)."""
        p, n, dev = self.perturbation, self.env.num_envs, self.env.device

        def uniform(low, high, *shape):
            return torch.as_tensor(rng.uniform(low, high, size=shape), dtype=torch.float32, device=dev)

        self._initial_q.copy_(self._standing_q)
        self._initial_q[:, 7:] += uniform(-p.joint_noise, p.joint_noise, n, self._standing_q.shape[1] - 7)
        self._initial_qd.zero_()
        self._initial_qd[:, 0:2] = uniform(-p.push_speed, p.push_speed, n, 2)
        self._initial_qd[:, 5] = uniform(-p.yaw_rate, p.yaw_rate, n)
        friction = uniform(*p.friction, n)
        self._mu.copy_(torch.where(self._world_shapes, friction[self._shape_world], self._mu))


class ProgramArchive:
    """The programs a search has scored, each with its mean fitness over every generation that ran it.

    A search carries its best program so far into the next generation (:meth:`best`), where it runs
    again from new starts; :meth:`add` takes that score into the program's mean, so a lucky first
    score is averaged away instead of being kept.
    """

    def __init__(self):
        self._entries: dict[bytes, list] = {}

    def __len__(self) -> int:
        return len(self._entries)

    def add(self, fitness: float, program: np.ndarray) -> None:
        """Record one generation's ``fitness`` of ``program`` (a program seen before: one more score)."""
        program = np.asarray(program, dtype=np.float64)
        entry = self._entries.setdefault(program.tobytes(), [0.0, 0, program.copy()])
        entry[0] += float(fitness)
        entry[1] += 1

    def ranked(self) -> list[tuple[float, int, np.ndarray]]:
        """``(mean fitness, generations scored, program)`` of every program, best first."""
        entries = [(total / count, count, program) for total, count, program in self._entries.values()]
        return sorted(entries, key=lambda e: -e[0])

    def best(self) -> np.ndarray:
        """The program of the best mean fitness."""
        if not self._entries:
            raise ValueError("the archive holds no program")
        return self.ranked()[0][2].copy()

    def distinct_best(self, count: int) -> np.ndarray:
        """The ``count`` best programs by mean fitness, ``(count, dim)``; the best fills up a shortfall."""
        out = [program for _, _, program in self.ranked()[:count]]
        out += [out[0]] * (count - len(out))
        return np.stack(out)


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the gait search."""

    out: Path = Path("runs/gait")
    """Directory of ``best.json`` and ``generations.csv``."""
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


class ProgramRunner:
    """Runs gait programs open loop from perturbed starts, in one batched world.

    Args:
        num_envs: Envs of the world (programs x starts per call).
        args: Options (track, duration, perturbation, device, seed).
        pmtg: Trajectory-generator settings; their ``gait`` is replaced by each call's programs.
    """

    def __init__(self, num_envs: int, args: Args, pmtg: PMTGConfig):
        from agile_newton.env import MentorEnv

        self.env = MentorEnv(
            num_envs,
            task=flat_task(episode_seconds=args.seconds),
            device=args.device,
            seed=args.seed,
            pmtg_config=dataclasses.replace(pmtg, gait=()),
        )
        self.args = args
        self.env_steps = 0
        self.starts = PerturbedStarts(self.env, args.perturbation)
        self._zero = torch.zeros(num_envs, self.env.action_dim, device=self.env.device)

    def run(self, programs: np.ndarray, rng: np.random.Generator, *, seed: int) -> dict[str, np.ndarray]:
        """Run ``programs`` ``(K, GAIT_DIM)``, each from ``num_envs / K`` new perturbed starts.

        Returns:
            ``(K, starts)`` arrays: ``score`` (see the module docstring), ``mean_speed``,
            ``peak_speed`` [m/s] and ``fell``.
        """
        env, k = self.env, len(programs)
        starts = env.num_envs // k
        gait = torch.as_tensor(np.repeat(programs, starts, axis=0), dtype=torch.float32, device=env.device)
        env.pmtg.set_gait(gait)
        self.starts.draw(rng)
        before = env.total_env_steps
        s = speeds(lambda obs: self._zero, env, seed=seed)
        self.env_steps += env.total_env_steps - before
        score = np.where(
            s["fell"], (s["distance"] - self.args.fall_cost) / self.args.seconds, s["mean_speed"]
        )
        return {key: value.reshape(k, starts) for key, value in {**s, "score": score}.items()}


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


def search(args: Args) -> dict:
    """Run the search; the result (also written to ``args.out``)."""
    args.validate()
    ckpt.check_writable(args.out)
    start = time.perf_counter()
    start_program = None if args.start is None else load_program(args.start)
    leg_offsets = args.leg_offsets if start_program is None else start_program.leg_offsets
    pmtg = PMTGConfig(leg_offsets=leg_offsets)
    runner = ProgramRunner(args.population * args.starts, args, pmtg)
    rng = np.random.default_rng(args.seed)
    mean = np.zeros(GAIT_DIM) if start_program is None else np.asarray(start_program.gait, dtype=np.float64)
    std = np.full(GAIT_DIM, args.init_std)
    elite_count = max(1, round(args.elite_fraction * args.population))
    archive = ProgramArchive()
    rows = []
    for generation in range(args.generations):
        programs = np.clip(mean + std * rng.standard_normal((args.population, GAIT_DIM)), -1.0, 1.0)
        if len(archive):
            programs[0] = archive.best()
        elif start_program is not None:
            programs[0] = mean
        result = runner.run(programs, rng, seed=args.seed + generation)
        fitness = result["score"].mean(1)
        order = np.argsort(-fitness)
        elite = programs[order[:elite_count]]
        mean, std = elite.mean(0), np.maximum(elite.std(0), args.min_std)
        for i in {0, *order[:elite_count].tolist()}:  # the carried program is scored again each time
            archive.add(fitness[i], programs[i])
        row = {
            "generation": generation,
            "env_steps": runner.env_steps,
            "wall_s": time.perf_counter() - start,
            "best_fitness": float(fitness[order[0]]),
            "elite_fitness": float(fitness[order[:elite_count]].mean()),
            "mean_fitness": float(fitness.mean()),
            "best_speed": float(result["mean_speed"][order[0]].mean()),
            "best_upright": float((~result["fell"][order[0]]).mean()),
            "std": float(std.mean()),
        }
        rows.append(row)
        print(
            f"gen {generation:3d}  best {row['best_fitness']:5.2f} (speed {row['best_speed']:.2f} m/s, "
            f"upright {row['best_upright']:.0%})  elite {row['elite_fitness']:5.2f}  "
            f"mean {row['mean_fitness']:5.2f}  std {row['std']:.3f}  {row['wall_s'] / 60:.1f} min",
            flush=True,
        )
    candidates = archive.distinct_best(args.final_candidates)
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
        "search": _plain(args),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "generations.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    ckpt.save_json(result, args.out / "best.json")
    print(f"best program: {args.out / 'best.json'}", flush=True)
    return result


def load_program(path: Path) -> PMTGConfig:
    """The PMTG settings of a program file written by the search (``best.json``).

    Raises:
        CheckpointError: The file is missing or is not a program file.
    """
    try:
        data = json.loads(Path(path).read_text())
        pmtg = data["pmtg"]
        return PMTGConfig(leg_offsets=tuple(pmtg["leg_offsets"]), gait=tuple(float(v) for v in pmtg["gait"]))
    except OSError as exc:
        raise ckpt.CheckpointError(f"cannot read {path}: {exc.strerror or exc}") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise ckpt.CheckpointError(f"{path} is not a gait program file ({exc})") from None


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


def _plain(args: Args) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(args), default=str))


def main(argv: list[str] | None = None) -> None:
    """Command line: search gait programs, or evaluate one (``--evaluate``); optionally write JSON."""
    args = tyro.cli(Args, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    torch.set_num_threads(1)
    with exit_on_error(catch=INPUT_ERRORS):
        if args.evaluate is None:
            result = search(args)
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
