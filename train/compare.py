r"""Paired comparison of evaluations: success rates with 95 % intervals and the exact McNemar test.

Two results evaluated over the same episodes (``train.eval`` at the same ``--seed``, episodes and
gap range: the same gap starts; or two programs' ``train.leap_search --evaluate`` at the same
``--seed`` and starts) are compared episode by episode. Given several pairs (one per
training seed, say), the episodes pool: the rates and the test are over all of them.

Example::

    python -m train.compare results/mentor_ab/gap_seed0/eval/eval_stage_3.json \\
        --against results/mentor_ab/gap_seed0/eval_baseline/eval_stage_baseline.json
    python -m train.compare A0.json A1.json A2.json --against B0.json B1.json B2.json --json ab.json

For each side: the rate and its Wilson 95 % interval; then the difference, the discordant
episodes (only A succeeds, only B succeeds) and the two-sided exact McNemar p-value (the binomial
test of the discordant pairs at one half).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Literal

import tyro

from agile_newton.errors import UserError
from train.errors import exit_on_error

Metric = Literal["success", "clean_success"]


@dataclasses.dataclass(kw_only=True)
class CompareArgs:
    """Options of the comparison."""

    results: tyro.conf.Positional[tuple[Path, ...]]
    """Evaluation JSONs of arm A (``train.eval --json`` or ``train.leap_search --evaluate --json``),
    one per pair."""
    against: tuple[Path, ...]
    """Evaluation JSONs of arm B, in the same order, each over the same episodes as its A."""
    metric: Metric = "success"
    """What an episode scores: ``success``, or ``clean_success`` (a success with no toe on the
    hurdle's top)."""
    json: Path | None = None
    """Also write the comparison to this JSON file."""


def wilson_interval(successes: int, n: int, *, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a binomial rate (95 % by default)."""
    if n <= 0:
        raise ValueError("a rate needs at least one episode")
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value of the discordant pairs (1 when there are none)."""
    n = only_a + only_b
    if n == 0:
        return 1.0
    k = min(only_a, only_b)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2.0 * tail)


def _scores(result: dict, metric: Metric, path: Path) -> tuple[list[bool], list[float]]:
    """Each episode's score and gap start.

    From ``train.eval``'s ``per_episode``, or from a program's evaluation (``train.leap_search
    --evaluate``), whose ``by_start`` lists them by start.
    """
    if result.get("per_episode"):
        episodes = result["per_episode"]
        won = [
            e["outcome"] == "success" and (metric == "success" or not e["hurdle_touched"]) for e in episodes
        ]
        return won, [e["gap_start"] for e in episodes]
    starts = result.get("by_start")
    if not starts:
        raise UserError(
            f"{path} holds no per-episode results: evaluate it again with train.eval --json "
            "(or train.leap_search --evaluate --json)"
        )
    touched = starts["touched_hurdle"] if metric == "clean_success" else [False] * len(starts["success"])
    return (
        [bool(won) and not bool(t) for won, t in zip(starts["success"], touched, strict=True)],
        starts["gap_start"],
    )


def compare(pairs: list[tuple[Path, Path]], *, metric: Metric = "success") -> dict:
    """Compare each pair's A and B episode by episode, pooled over the pairs.

    Raises:
        UserError: A file lacks per-episode results, or a pair was not evaluated on the same episodes.
    """
    a_wins, b_wins = [], []
    for path_a, path_b in pairs:
        a, starts_a = _scores(json.loads(path_a.read_text()), metric, path_a)
        b, starts_b = _scores(json.loads(path_b.read_text()), metric, path_b)
        if starts_a != starts_b:
            raise UserError(
                f"{path_a} and {path_b} were not evaluated on the same episodes (gap starts differ)"
            )
        a_wins += a
        b_wins += b
    n = len(a_wins)
    only_a = sum(x and not y for x, y in zip(a_wins, b_wins, strict=True))
    only_b = sum(y and not x for x, y in zip(a_wins, b_wins, strict=True))
    rate_a, rate_b = sum(a_wins) / n, sum(b_wins) / n
    return {
        "metric": metric,
        "episodes": n,
        "pairs": [[str(a), str(b)] for a, b in pairs],
        "a_rate": rate_a,
        "a_interval": wilson_interval(sum(a_wins), n),
        "b_rate": rate_b,
        "b_interval": wilson_interval(sum(b_wins), n),
        "difference": rate_a - rate_b,
        "only_a": only_a,
        "only_b": only_b,
        "p_value": mcnemar_exact(only_a, only_b),
    }


def main(argv: list[str] | None = None) -> None:
    """Command line: print (and optionally write) the paired comparison."""
    args = tyro.cli(CompareArgs, args=argv, description=__doc__.split("\n\n")[0])
    with exit_on_error(catch=(UserError, OSError, ValueError, KeyError)):
        if len(args.results) != len(args.against) or not args.results:
            raise UserError(f"{len(args.results)} results against {len(args.against)}: give one B per A")
        out = compare(list(zip(args.results, args.against, strict=True)), metric=args.metric)
        lo_a, hi_a = out["a_interval"]
        lo_b, hi_b = out["b_interval"]
        print(
            f"{out['metric']} over {out['episodes']} paired episodes: A {out['a_rate']:.0%} "
            f"({lo_a:.0%}-{hi_a:.0%}), B {out['b_rate']:.0%} ({lo_b:.0%}-{hi_b:.0%}); difference "
            f"{100 * out['difference']:+.0f} points; only A {out['only_a']}, only B {out['only_b']}; "
            f"exact McNemar p = {out['p_value']:.2g}"
        )
        if args.json is not None:
            args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    sys.exit(main())
