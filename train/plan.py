"""A declared training plan: a typed list of tool calls, each writing its own subfolder of a run directory.

A :class:`Step` is one command-line tool of ``train/`` (``train.gait_search``, ``train.leap_search``,
``train.stage``, ``train.eval``, ``train.analyze``) with its options, in which :class:`Output`
stands for a file an earlier step wrote. :func:`run_plan` runs the steps in order, each as
``python -m TOOL ARGS`` in a process of its own, and records each finished one in
``RUN_DIR/plan.json`` with its env steps, wall time and the rates it reached: a finished step is
skipped, one cut short is run again with ``--resume`` where it saved a state to continue from
(:attr:`Step.state`) and from its start where it had not, and the end prints the table of every
step.

A :class:`Step` with ``repeat`` runs again from its own result until a rate reaches its goal
(``Repeat.rate`` >= ``Repeat.goal``) or it has run ``Repeat.most`` times; each repeat is a step of
its own (``NAME``, ``NAME_2``, ...), and later steps' :class:`Output` of ``NAME`` take the last.
With ``Repeat.check``, an evaluation step runs after each of them (``NAME_CHECK``, ``NAME_2_CHECK``,
... for a check named ``CHECK``; its :class:`Output` of ``NAME`` is the run just made) and its
figures decide instead: a search's own final runs pick the best of its candidates over starts that
chose it, and so overstate it. A checked step keeps its best run by the check: the next repeat
starts from it, and later steps' :class:`Output` of ``NAME`` take it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from train import checkpoint as ckpt

PLAN_FILE = "plan.json"
"""The record of a run directory's finished steps."""


@dataclasses.dataclass(frozen=True)
class Output:
    """A file written by the earlier step ``step``, relative to that step's folder (``"."``: the folder)."""

    step: str
    file: str = "best.json"


@dataclasses.dataclass(frozen=True, kw_only=True)
class Repeat:
    """Run a step again, from its own result, until ``rate`` of its result reaches ``goal``."""

    rate: str
    """Key of the step's figures (:func:`figures`) that decides, e.g. ``success_rate``."""
    goal: float
    """Rate at which the step is done [0-1]."""
    most: int
    """Most runs of the step, the first included."""
    start_option: str = "--start"
    """The option by which a repeat starts from the run before it."""
    check: Step | None = None
    """A step run after each run (an evaluation of its result), whose figures hold ``rate``; its
    record's name is the run's followed by ``_`` and the check's name. The best run by it is the
    step's output. ``None``: the run's own figures decide, and the last run is the output."""
    patience: int | None = None
    """With a ``check``: stop once this many runs in a row have checked no better than the best run
    before them (a search that has stopped climbing). ``None``: run until the goal or ``most``."""

    def __post_init__(self):
        if self.patience is not None and (self.check is None or self.patience < 1):
            raise ValueError(f"a repeat's patience needs a check and at least 1 run, not {self.patience}")


@dataclasses.dataclass(frozen=True, kw_only=True)
class Step:
    """One tool call of a plan.

    Attributes:
        name: The step's name, and the folder it writes under the run directory.
        tool: The module run as ``python -m TOOL``.
        args: Its options; an :class:`Output` becomes the path of an earlier step's file,
            ``"{out}"`` the step's folder and ``"{run_dir}"`` the run directory.
        result: The file, relative to the step's folder, whose figures the table reports.
        repeat: Run the step again from its own result until a rate reaches a goal.
        state: The file, relative to the step's folder, in which the tool keeps the state that
            ``--resume`` continues a cut run from (a search's ``search_state.json``, a stage's
            ``last.pt``); a step cut short before it wrote one, or whose tool keeps none
            (``None``), runs again from its start.
    """

    name: str
    tool: str
    args: tuple[str | Output, ...]
    result: str = "best.json"
    repeat: Repeat | None = None
    state: str | None = "search_state.json"


def _resolve(arg: str | Output, out: Path, outputs: dict[str, Path]) -> str:
    if isinstance(arg, Output):
        if arg.step not in outputs:
            raise ValueError(f"an option names the output of step {arg.step!r}, which has not run before it")
        return str(outputs[arg.step] / arg.file)
    return arg.replace("{out}", str(out)).replace("{run_dir}", str(out.parent))


def command(step: Step, run_dir: Path, outputs: dict[str, Path], *, name: str | None = None) -> list[str]:
    """The command line of ``step`` (as the step ``name``, default its own) in ``run_dir``."""
    out = run_dir / (name or step.name)
    return [sys.executable, "-m", step.tool, *(_resolve(a, out, outputs) for a in step.args)]


def figures(path: Path) -> dict:
    """The env steps, wall time and rates of a step's result file (a JSON of one of the tools)."""
    data = json.loads(path.read_text())
    keep = {"env_steps", "wall_s", "mean_speed"}  # and a gait search's speed [m/s]
    rates = {k: v for k, v in data.items() if k.endswith("_rate") and isinstance(v, int | float)}
    if isinstance(data.get("best_member"), int):  # a stage's summary: its best member's rates
        member = data["best_member"]
        rates |= {k: v[member] for k, v in data.items() if k.endswith("_rate") and isinstance(v, list)}
    if "upright" in data and data.get("final_starts"):  # a gait search: upright starts of its final runs
        rates["upright_rate"] = data["upright"] / data["final_starts"]
    return {**{k: data[k] for k in keep if k in data}, **rates}


def _load_record(run_dir: Path) -> dict:
    path = run_dir / PLAN_FILE
    return json.loads(path.read_text()) if path.exists() else {"steps": {}}


def _repeats(step: Step) -> list[str]:
    count = step.repeat.most if step.repeat is not None else 1
    return [step.name if i == 0 else f"{step.name}_{i + 1}" for i in range(count)]


def run_plan(
    steps: Sequence[Step],
    run_dir: Path,
    *,
    header: dict | None = None,
    dry_run: bool = False,
    stop_after: str | None = None,
) -> dict:
    """Run the ``steps`` in ``run_dir`` in order: finished ones skipped, a cut one resumed.

    Args:
        steps: The plan.
        run_dir: The run directory; each step writes ``RUN_DIR/<name>/``.
        header: Plain data recorded in ``plan.json`` (the task and seed); a run directory whose
            record holds another header is refused.
        dry_run: Print the commands instead of running them.
        stop_after: End the run after the step of this name (and its repeats).

    Returns:
        The record: ``header`` and, per finished step, its command and figures.

    Raises:
        ValueError: A step names the output of one that does not run before it, or two steps share
            a name.
        RuntimeError: ``run_dir`` holds the run of another header, or a step's tool failed.
    """
    names = [name for step in steps for run in _repeats(step) for name in (run, *_check_names(step, run))]
    if len(set(names)) != len(names):
        raise ValueError(f"the plan's step names repeat: {names}")
    if stop_after is not None and stop_after not in {step.name for step in steps}:
        raise ValueError(f"no step {stop_after!r} to stop after; the steps are {[s.name for s in steps]}")
    if not dry_run:
        run_dir.mkdir(parents=True, exist_ok=True)
    record = _load_record(run_dir)
    if header is not None and record.get("header", header) != header:
        raise RuntimeError(
            f"{run_dir} holds the run of {record['header']}, not of {header}: choose another run directory"
        )
    record["header"] = header
    outputs: dict[str, Path] = {}
    for step in steps:
        previous: str | None = None  # the run a repeat starts from: the last, or the best checked
        best = -math.inf
        stale = 0  # checked runs in a row no better than the best before them
        for count, name in enumerate(_repeats(step)):
            args = step.args
            if previous is not None:
                args = _restart(step, previous, count)
            done = _run(dataclasses.replace(step, args=args), name, run_dir, outputs, record, dry_run=dry_run)
            outputs[step.name] = outputs[name] = run_dir / name
            if step.repeat is None:
                continue
            for check_name in _check_names(step, name):
                done = _run(step.repeat.check, check_name, run_dir, outputs, record, dry_run=dry_run)
            rate = done.get(step.repeat.rate, math.nan)
            improved = previous is None or rate > best
            stale = 0 if improved else stale + 1
            if improved or step.repeat.check is None or dry_run:
                previous, best = name, rate
            outputs[step.name] = run_dir / previous
            if not dry_run and (rate >= step.repeat.goal or stale == step.repeat.patience):
                break
        if step.name == stop_after:
            break
    if not dry_run:
        print(table(record), flush=True)
    return record


def _check_names(step: Step, run: str) -> tuple[str, ...]:
    check = step.repeat.check if step.repeat is not None else None
    return () if check is None else (f"{run}_{check.name}",)


def _run(
    step: Step, name: str, run_dir: Path, outputs: dict[str, Path], record: dict, *, dry_run: bool
) -> dict:
    """Run ``step`` as ``name`` unless ``record`` holds it finished; its record (``{}``: a dry run)."""
    cmd = command(step, run_dir, outputs, name=name)
    out = run_dir / name
    done = record["steps"].get(name)
    if dry_run:
        print(" ".join(["python", *cmd[1:]]))
        return {}
    if done is not None:
        print(f"[plan] {name}: finished before, skipped", flush=True)
        return done
    if step.state is not None and (out / step.state).exists():
        cmd.append("--resume")
    out.mkdir(parents=True, exist_ok=True)
    print(f"[plan] {name}: {' '.join(cmd[1:])}", flush=True)
    started = time.perf_counter()
    rc = subprocess.call(cmd, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    if rc != 0:
        raise RuntimeError(f"step {name} failed (exit code {rc}); run the plan again to resume it")
    result = figures(out / step.result)
    done = {
        "command": " ".join(["python", *cmd[1:]]),
        **result,
        # the tool's own wall time spans the runs of a cut step before its resume
        "wall_s": max(time.perf_counter() - started, result.get("wall_s", 0.0)),
    }
    record["steps"][name] = done
    ckpt.save_json(record, run_dir / PLAN_FILE)
    return done


def _restart(step: Step, previous: str, count: int) -> tuple[str | Output, ...]:
    """``step``'s options for its ``count``-th repeat: started from ``previous``, at another seed.

    The start option takes ``previous``'s result (added if the step has none), and ``--seed``, if
    the step has one, grows by ``count``.
    """
    option = step.repeat.start_option
    args = list(step.args)
    new = Output(previous, step.result)
    if option in args:
        args[args.index(option) + 1] = new
    else:
        args += [option, new]
    if "--seed" in args:
        at = args.index("--seed") + 1
        args[at] = str(int(args[at]) + count)
    return tuple(args)


def table(record: dict) -> str:
    """The table of a record's finished steps: env steps, wall time and the rates they reached."""
    rows = record["steps"]
    rates = (
        "success_rate", "cleared_rate", "crossed_rate", "cleared_gap_rate",
        "eval_success_rate", "eval_cleared_gap_rate",
    )  # fmt: skip
    lines = [f"{'step':<22} {'env steps':>12} {'wall [min]':>10}  rates"]
    total_steps = total_wall = 0.0
    for name, row in rows.items():
        steps = row.get("env_steps", 0) or 0
        total_steps += steps
        total_wall += row["wall_s"]
        shown = "  ".join(
            f"{k.removesuffix('_rate')} {row[k]:.0%}" for k in (*rates, "upright_rate") if k in row
        )
        if "mean_speed" in row:
            shown += f"  speed {row['mean_speed']:.2f} m/s"
        lines.append(f"{name:<22} {steps:>12,} {row['wall_s'] / 60:>10.1f}  {shown}")
    lines.append(f"{'all':<22} {int(total_steps):>12,} {total_wall / 60:>10.1f}")
    return "\n".join(lines)
