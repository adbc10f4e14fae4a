"""Train one stage of the mentor pipeline (the paper's Algorithm 1) for a whole population at once.

Example::

    python -m train.stage --stage 1 --num-envs 64   # over the course's shipped leap program
    python -m train.stage --stage 1 --num-envs 64 --leap-program None   # over the plain PMTG trot
    python -m train.stage --stage 2 --num-envs 64 --run-dir runs/gap
    python -m train.stage --stage 1 --resume --run-dir runs/gap
    python -m train.stage --stage 1 --leap-program results/leap_gx/search_0.5_more/best.json --gap-size 0.5

Stage 1 draws one mentor per member and trains every member in one batched world. Stages 2
and 3 start every member from the previous stage's best policy with the best mentor fixed.
The baseline trains without a mentor on the final task. ``--init-from PATH`` starts every member
of stage 1 or the baseline from the policy of another stage result (a ``best.pt`` of the same
``--algo``, ``--sim.*`` and ``--pmtg.*``, e.g. one trained on the flat track by
``benchmarks.top_speed``) instead of from scratch. A stage that starts from another policy takes
its mean, critic and normaliser; PPO's action std starts at the stage's own ``--ppo.init-noise-std``.
``--leap-program FILE`` trains over a leap program file of ``train.leap_search``: its settings are
the ``--pmtg.*`` ones (:func:`train.stage_options.with_leap_program`). By default
(``--leap-program shipped``) a stage trains over the program of the run it continues, and a new
run over the course's registered program (:data:`train.jump_tasks.TASKS`: the 0.9 m gap's of
``results/paper``, the hurdle's of ``results/paper_hurdle``); with ``--pmtg.*`` options or
``--init-from`` over none, as ``--leap-program None`` (:func:`train.stage_options.shipped_program`).
After training, every member is evaluated on the end state of the stage's curriculum; the best one
becomes the stage result, and the last line printed gives its cleared and success rates.

Files in ``RUN_DIR/stage_<stage>/``: ``config.json`` (the resolved options), ``metrics.csv``
(per member and iteration, with the iteration's wall time and, for PPO, the update's share
of it in seconds), ``last.pt`` (full trainer state and the options, for ``--resume``), ``best.pt``
(the best member's policy, normaliser, mentor, config, the simulation and PMTG settings, and the
observation layout and action width it was trained for: :func:`train.stage_result.stage_result`) and
``summary.json``. ``config.json``, ``last.pt`` and ``best.pt`` also record the code that wrote
them: its git commit, whether the checkout differed from it, and a hash of the difference
(``"code"``, :func:`train.provenance.code_revision`).

``metrics.csv`` also holds the learner's figures of every iteration
(:data:`train.worker.LEARNING_METRICS`: PPO's learning rate, KL divergence, entropy, losses, clip
fraction, gradient norm and the action std of the TG and of the residual actions; ARS's step size
and noise std; NaN where the learner has none; :mod:`train.stage_metrics`). ``--logger tensorboard``
also writes its columns to TensorBoard event files in ``RUN_DIR/stage_<stage>/tensorboard/``
(:mod:`train.tensorboard_log`).

``--resume`` continues from ``last.pt`` with the options the run was started with: it refuses
any other option that would change the results (naming it; :mod:`train.stage_resume`);
``--iterations`` may only grow, and ``--workers``, ``--ray-address`` and ``--logger`` may change.
A stage that finished (it holds a ``summary.json``), given its options again, says so in one line
and exits 0; ``--resume`` with more ``--iterations`` trains it on from ``last.pt``. Training stops
with an error when a member's loss or parameters become non-finite; ``last.pt`` then keeps the
last finite iteration.
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import tyro
import warp as wp
from tqdm import tqdm

from agile_newton.task import TaskConfig, final_gap_size
from train import checkpoint, run_lock
from train.errors import OutputError, RunStopped, TrainingError, WorkerLostError, exit_on_error
from train.provenance import CODE_KEY, code_revision
from train.search import plan_exploits, rank_members
from train.stage_metrics import (
    METRIC_FIELDS,
    episode_diagnostics,
    finite_or_nan,
    truncate_log,
    write_exploits,
    write_metrics,
)
from train.stage_options import StageArgs, plain_options, stage_task, validate, with_leap_program
from train.stage_result import PolicyCheckpoint, stage_result
from train.stage_resume import (
    finished_summary,
    previous_result,
    resumed_state,
    warm_start,
    with_own_noise,
)
from train.tensorboard_log import EVENT_DIR, TensorBoardLog
from train.worker import LEARNING_METRICS, WorkerGroup, WorkerSpec, check_ray_address


@dataclasses.dataclass
class _StageRun:
    """State of a stage between setup, the training loop and the finish."""

    out: Path
    group: WorkerGroup
    task: TaskConfig
    """The stage's training task."""
    start_iteration: int
    env_steps: int
    search_returns: list[np.ndarray] = dataclasses.field(default_factory=list)
    """Training returns of the iterations since the last PBT step."""
    search_cleared: list[np.ndarray] = dataclasses.field(default_factory=list)
    """Training cleared-gap rates of the iterations since the last PBT step."""
    saved_iteration: int = 0
    """Iterations that ``last.pt`` holds (0: none saved)."""
    events: TensorBoardLog | None = None
    """The TensorBoard copy of ``metrics.csv`` (``--logger tensorboard``)."""
    code: dict = dataclasses.field(default_factory=dict)
    """The code revision the run records in its files (:func:`~train.provenance.code_revision`)."""


def _setup(args: StageArgs, hold: Callable[[], None]) -> _StageRun:
    """Check the run dir, start the workers from scratch, a warm start or ``last.pt`` (options checked).

    ``hold()`` takes the stage's lock (:func:`train.run_lock.hold_stage`): before its files are read
    when the stage directory exists, else before it is created, so that nothing of a refused run
    is left behind.
    """
    if args.ray_address is not None:
        check_ray_address(args.ray_address)  # before any file is read or written
    out = args.stage_dir
    held = out.is_dir()
    if held:
        hold()
    task = stage_task(args)
    previous = previous_result(args)
    start = previous
    if args.init_from is not None and not args.resume:  # a resumed run starts from last.pt
        start = warm_start(args.init_from, args)
    resumed = resumed_state(args)
    if not held:
        hold()
    checkpoint.check_writable(out, what="run directory")  # before any world is built
    checkpoint.remove_temporaries(out)  # left by a save that was killed

    code = code_revision()
    mentors = resumed["mentors"] if resumed is not None else _initial_mentors(args, previous)
    group = _start_workers(args, task, mentors)
    run = _StageRun(out=out, group=group, task=task, start_iteration=0, env_steps=0, code=code)
    try:
        if resumed is not None:
            _restore(run, resumed)
        elif start is not None:
            run.group.call("load_member_state_dict", with_own_noise(start, args).policy)
        _begin(args, run)
    except BaseException:
        run.group.close()
        raise
    return run


def _initial_mentors(args: StageArgs, previous: PolicyCheckpoint | None) -> np.ndarray:
    """The previous stage's best mentor for every member, or (stage 1, baseline) one drawn per member."""
    if previous is not None:
        return np.asarray(previous.mentor, np.float32)
    return args.mentor_ranges.sample(args.population, np.random.default_rng(args.seed))


def _start_workers(args: StageArgs, task: TaskConfig, mentors: np.ndarray) -> WorkerGroup:
    """The workers of the whole population on ``task``, their members given ``mentors``."""
    spec = WorkerSpec(
        algo=args.algo,
        config=args.trainer_config,
        task=task,
        sim=args.sim,
        pmtg=args.pmtg,
        device=args.device,
        seed=args.seed,
        envs_per_member=args.num_envs // args.population,
        eval_envs_per_member=args.eval_envs_per_member,
        first_member=0,
        member_count=args.population,
    )
    return WorkerGroup(
        spec,
        population=args.population,
        mentors=mentors,
        worker_count=args.workers,
        ray_address=args.ray_address,
    )


def _restore(run: _StageRun, resumed: dict) -> None:
    """Put the training state of ``last.pt`` into the workers and ``run``.

    Raises:
        CheckpointError: The state does not fit these options (population, networks, algorithm).
    """
    last_path = run.out / "last.pt"
    try:
        run.group.load_state_dict(resumed["trainer"])
    except (KeyError, RuntimeError, ValueError, IndexError) as exc:
        raise checkpoint.CheckpointError(
            f"{last_path} does not match these options (population, network sizes, algorithm): {exc}"
        ) from exc
    run.start_iteration, run.env_steps = resumed["iteration"], resumed["env_steps"]
    run.saved_iteration = run.start_iteration
    run.search_returns = [np.asarray(r) for r in resumed.get("search_returns", [])]
    run.search_cleared = [np.asarray(r) for r in resumed.get("search_cleared", [])]
    if "gap_levels" in resumed:  # files of older versions start every env at level 0
        try:
            run.group.call_per_member("set_gap_levels", resumed["gap_levels"])
        except ValueError as exc:
            raise checkpoint.CheckpointError(f"{last_path}: {exc}") from None


def _begin(args: StageArgs, run: _StageRun) -> None:
    """Cut the logs back to the start iteration, write ``config.json``, start the workers' envs."""
    truncate_log(run.out / "metrics.csv", run.start_iteration, METRIC_FIELDS)
    truncate_log(run.out / "pbt.csv", run.start_iteration)
    run.out.mkdir(parents=True, exist_ok=True)
    checkpoint.save_json(
        {
            "stage": args.stage,
            "args": dataclasses.asdict(args),
            "task": dataclasses.asdict(run.task),
            CODE_KEY: run.code,
        },
        run.out / "config.json",
    )
    run.group.call("start", args.seed + run.start_iteration)
    if args.logger == "tensorboard":
        run.events = TensorBoardLog(run.out / EVENT_DIR, first_iteration=run.start_iteration)


def _log_metrics(run: _StageRun, rows: list[dict]) -> None:
    """Write ``rows`` to ``metrics.csv`` and, with ``--logger tensorboard``, to the event files."""
    write_metrics(run.out / "metrics.csv", rows)
    if run.events is not None:
        run.events.write(rows)


def _evaluate(group: WorkerGroup) -> dict[str, np.ndarray]:
    results = group.call("evaluate")
    keys = ("return_mean", "success_rate", "cleared_gap_rate")
    return {key: group.per_member(results, key) for key in keys}


def _search_step(
    args: StageArgs, run: _StageRun, iteration: int, train_return: np.ndarray, cleared: np.ndarray
) -> None:
    """Record the iteration's figures for population-based training (PBT), and exploit when due.

    Every ``search.interval`` iterations the worst members take the policy and a perturbed mentor of
    the best (ranked by ``search.ranking``); each exploit is a row of ``pbt.csv``.
    """
    run.search_returns.append(train_return)
    run.search_cleared.append(cleared)
    if (iteration + 1) % args.search.interval or iteration + 1 >= args.iterations:
        return
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a member that finished no episode: NaN
        returns = np.nanmean(np.stack(run.search_returns), axis=0)
        cleared_rate = np.nanmean(np.stack(run.search_cleared), axis=0) if run.search_cleared else None
    run.search_returns, run.search_cleared = [], []
    group = run.group
    mentors = np.concatenate(group.call("mentors"))
    exploits = plan_exploits(
        returns,
        mentors,
        cleared=cleared_rate,
        config=args.search,
        ranges=args.mentor_ranges,
        seed=args.seed,
        iteration=iteration,
    )
    states = {e.source: group.call_member(e.source, "member_state_dict") for e in exploits}
    for e in exploits:
        group.call_member(e.target, "copy_member", states[e.source], e.mentor)
    write_exploits(run.out / "pbt.csv", iteration, exploits, returns)


def _train(args: StageArgs, run: _StageRun) -> None:
    """The training loop: one iteration of every member, its metrics and ``last.pt`` after each."""
    group = run.group
    bar = tqdm(
        range(run.start_iteration, args.iterations),
        initial=run.start_iteration,
        total=args.iterations,
        desc=f"stage {args.stage}",
        unit="it",
        file=sys.stderr,
        dynamic_ncols=True,
    )
    for iteration in bar:
        t0 = time.perf_counter()
        results = group.call(
            "train_iteration", progress=iteration / args.iterations, seed=args.seed + iteration
        )
        _stop_if_nonfinite(group, iteration, run.out)
        iteration_steps = int(sum(int(r["env_steps"]) for r in results))
        run.env_steps += iteration_steps
        iteration_s = time.perf_counter() - t0
        train_return = group.per_member(results, "train_return")
        diagnostics = episode_diagnostics(group, results)
        learning = {key: group.per_member(results, key) for key in LEARNING_METRICS}
        train_success = group.per_member(results, "train_success")
        update_s = np.concatenate(
            [
                np.full(len(members), float(r["update_s"]))
                for r, members in zip(results, group.ranges, strict=True)
            ]
        )
        evaluation = None
        if args.eval_every and (iteration + 1) % args.eval_every == 0 and iteration + 1 < args.iterations:
            evaluation = _evaluate(group)
        rows = [
            {
                "iteration": iteration,
                "env_steps": run.env_steps,
                "member": p,
                "train_return": finite_or_nan(train_return[p]),
                "train_success": finite_or_nan(train_success[p]),
                "eval_return": finite_or_nan(evaluation["return_mean"][p]) if evaluation else float("nan"),
                "eval_success": finite_or_nan(evaluation["success_rate"][p]) if evaluation else float("nan"),
                "progress": iteration / args.iterations,
                "iteration_s": iteration_s,
                "update_s": finite_or_nan(update_s[p]),
                **{key: finite_or_nan(values[p]) for key, values in diagnostics.items()},
                **{key: finite_or_nan(values[p]) for key, values in learning.items()},
            }
            for p in range(args.population)
        ]
        _log_metrics(run, rows)
        if args.search.kind == "pbt":
            _search_step(args, run, iteration, train_return, diagnostics["cleared_gap"])
        checkpoint.save(
            {
                "trainer": group.state_dict(),
                "iteration": iteration + 1,
                "env_steps": run.env_steps,
                "mentors": np.concatenate(group.call("mentors")),
                "gap_levels": np.concatenate(group.call("gap_levels")),
                "search_returns": [r.tolist() for r in run.search_returns],
                "search_cleared": [r.tolist() for r in run.search_cleared],
                "args": plain_options(args),
                CODE_KEY: run.code,
            },
            run.out / "last.pt",
            per_member="trainer",
            population=args.population,
        )
        run.saved_iteration = iteration + 1
        finite = train_return[np.isfinite(train_return)]
        bar.set_postfix(
            best=f"{finite.max():.2f}" if finite.size else "-",
            mean=f"{finite.mean():.2f}" if finite.size else "-",
            sps=f"{iteration_steps / iteration_s:.0f}",
        )
    bar.close()


def _stop_if_nonfinite(group: WorkerGroup, iteration: int, out: Path) -> None:
    """Raise :class:`~train.errors.TrainingError` if a member's loss or state became non-finite.

    It is called before the iteration's metrics and ``last.pt`` are written.
    """
    flags = group.call("nonfinite")
    loss, state = group.per_member(flags, "loss"), group.per_member(flags, "state")
    if loss.any() or state.any():
        what = {(True, False): "loss", (False, True): "parameters"}.get(
            (bool(loss.any()), bool(state.any())), "loss and parameters"
        )
        members = [int(p) for p in np.flatnonzero(loss | state)]
        kept = f"{out / 'last.pt'} keeps the {iteration} before it" if iteration else "nothing was saved"
        raise TrainingError(
            f"training stopped: non-finite {what} of member(s) {members} in iteration {iteration + 1}; {kept}"
        )


def _finish(args: StageArgs, run: _StageRun) -> dict:
    """Evaluate every member, keep the best one's policy in ``best.pt``, write the summary."""
    group = run.group
    mentors = np.concatenate(group.call("mentors"))
    evaluation = _evaluate(group)
    eval_return = evaluation["return_mean"]
    best = int(rank_members(eval_return, evaluation["cleared_gap_rate"], ranking=args.search.ranking)[-1])
    _log_metrics(
        run,
        [
            {
                "iteration": args.iterations,
                "env_steps": run.env_steps,
                "member": p,
                "train_return": float("nan"),
                "train_success": float("nan"),
                "eval_return": finite_or_nan(eval_return[p]),
                "eval_success": finite_or_nan(evaluation["success_rate"][p]),
                "progress": 1.0,
                "iteration_s": float("nan"),
                "update_s": float("nan"),
            }
            for p in range(args.population)
        ],
    )
    result = stage_result(
        algo=args.algo,
        stage=args.stage,
        course=args.course,
        member=best,
        policy=group.call_member(best, "member_state_dict"),
        mentor=mentors[best],
        config=args.trainer_config,
        sim=args.sim,
        pmtg=args.pmtg,
        eval_return=eval_return[best],
        code=run.code,
    )
    checkpoint.save(result, run.out / "best.pt")
    summary = {
        "stage": args.stage,
        "course": args.course,
        "algo": args.algo,
        "population": args.population,
        "num_envs": args.num_envs,
        "workers": args.workers,
        "iterations": args.iterations,
        "env_steps": run.env_steps,
        "gap_size": final_gap_size(run.task),
        "best_member": best,
        "best_mentor": [float(v) for v in mentors[best]],
        "eval_return": [finite_or_nan(v) for v in eval_return],
        "eval_success_rate": [finite_or_nan(v) for v in evaluation["success_rate"]],
        "best_eval_return": finite_or_nan(eval_return[best]),
        "eval_cleared_gap_rate": [finite_or_nan(v) for v in evaluation["cleared_gap_rate"]],
        "ranking": args.search.ranking,
    }
    checkpoint.save_json(summary, run.out / "summary.json")
    return summary


def run_stage(args: StageArgs) -> dict:
    """Train one stage and return its summary (also written to ``summary.json``).

    A ``--leap-program`` file (``shipped`` resolved to one, or to none) is read into the PMTG
    settings first (:func:`~train.stage_options.with_leap_program`).
    The stage's directory is held exclusively while it trains (:func:`train.run_lock.hold_stage`).

    Raises:
        OptionError: Options that cannot work (:func:`~train.stage_options.validate`), or a
            stage directory that holds a result without ``--resume``.
        CheckpointError: What the stage starts from is missing or does not fit these options
            (:mod:`train.stage_resume`).
        RunLockedError: Another process trains this stage or runs a pipeline in ``run_dir``.
        RunStopped: A save failed (a full disk, ...) or a worker was lost; the message says what
            the stage's files keep.
    """
    args = with_leap_program(args)
    validate(args)
    with contextlib.ExitStack() as locks:
        run = _setup(args, lambda: locks.enter_context(run_lock.hold_stage(args.run_dir, args.stage)))
        try:
            _train(args, run)
            return _finish(args, run)
        except (OutputError, WorkerLostError) as exc:
            raise _stopped(exc, run) from None
        finally:
            run.group.close()
            if run.events is not None:
                run.events.close()


def _stopped(exc: Exception, run: _StageRun) -> RunStopped:
    """The error of a run stopped by ``exc``, naming what its files keep to resume from."""
    last = run.out / "last.pt"
    if run.saved_iteration:
        return RunStopped(f"{exc}; {last} keeps iteration {run.saved_iteration}", resumable=True)
    return RunStopped(f"{exc}; nothing was saved: start the stage again", resumable=False)


def main(argv: list[str] | None = None) -> None:
    """Command line: train one stage for the whole population and print its result in one line.

    The line gives the best member's cleared and success rates over its evaluation episodes
    (:func:`result_line`). A stage that finished with these options is not trained again: one line
    says so.
    """
    args = tyro.cli(StageArgs, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.log_level = wp.LOG_WARNING
    with exit_on_error(resume="train.stage", argv=argv):
        args = with_leap_program(args)
        validate(args)
        finished = finished_summary(args)
        summary = run_stage(args) if finished is None else None
    if summary is None:
        print(
            f"stage {args.stage} already finished: results in {args.stage_dir} (summary.json); nothing to do"
        )
        return
    print(result_line(summary, episodes=args.eval_envs_per_member, where=args.stage_dir))


def result_line(summary: dict, *, episodes: int, where: Path) -> str:
    """The line that ends a stage: its best member's evaluation (cleared and success rates, return).

    Args:
        summary: The stage's summary (:func:`run_stage`).
        episodes: Evaluation episodes of every member.
        where: The stage's directory.
    """
    best = summary["best_member"]
    gap = f"{summary['gap_size']:g} m gap"
    obstacle = f"the {gap}" if summary["course"] == "gap" else f"the hurdle ({gap})"

    def rate(key: str) -> str:
        value = summary[key][best]
        return f"{value:.0%}".replace("%", " %") if np.isfinite(value) else "-"

    return (
        f"stage {summary['stage']}: best member {best} over {episodes} evaluation episodes at {obstacle}: "
        f"cleared rate {rate('eval_cleared_gap_rate')}, success rate {rate('eval_success_rate')}, "
        f"return {summary['best_eval_return']:.3f}; {summary['env_steps']} env steps, results in {where}"
    )


if __name__ == "__main__":
    main()
