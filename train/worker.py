"""Workers that train a share of a stage population, in this process or as Ray actors.

A :class:`MemberWorker` owns the members ``[first_member, first_member + member_count)`` of a
stage: one batched :class:`~agile_newton.env.MentorEnv` for their training envs, one for their
evaluation episodes (built once, on first use) and their learner (PPO or ARS). Every random
draw of a member comes from streams of its own (:mod:`agile_newton.seeding`), so a member
trains the same whichever worker it is on and whoever shares that worker with it.

A :class:`WorkerGroup` splits a population over ``worker_count`` workers and calls them
together. Every worker pins torch to one thread. With one worker it runs in this process;
with more, each worker is a Ray actor with
one CPU, on a local Ray started for the run or on an existing cluster
(``ray_address``), so a population can spread over several machines.

Trainer states are member-first (every tensor's leading dimension is the member), so the
states of the workers concatenate into the state of one trainer of the whole population
(:func:`~agile_newton.learn.concat_member_states`) and split back
(:func:`~agile_newton.learn.slice_member_state`): a checkpoint does
not depend on how many workers wrote it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import re
import signal
import socket
import threading
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np
import torch

from agile_newton.errors import OptionError
from agile_newton.learn import (
    Algorithm,
    Trainer,
    TrainerConfig,
    concat_member_states,
    make_trainer,
    slice_member_state,
)
from agile_newton.pmtg import ACTION_LAYOUT, PMTGConfig
from agile_newton.sim import SimConfig
from agile_newton.task import TaskConfig, final_task
from train.errors import WorkerLostError

__all__ = [
    "LEARNING_METRICS",
    "MemberWorker",
    "WorkerGroup",
    "WorkerLostError",
    "WorkerSpec",
    "check_ray_address",
    "connect_ray",
    "split_members",
    "start_local_ray",
]

EVAL_SEED_OFFSET = 1000
"""Evaluation envs are seeded with the run's seed plus this offset."""
LEARNING_METRICS = (
    "learning_rate",
    "kl",
    "entropy",
    "surrogate_loss",
    "value_loss",
    "clip_fraction",
    "grad_norm",
    *(f"action_std_{part}" for part in ACTION_LAYOUT),
    "noise_std",
)
"""The learner's figures of an iteration, per member (NaN where the learner has none). PPO's
update: the learning rate after it, the KL divergence from the rollout's policy, the entropy,
the surrogate and value losses, the fraction of clipped ratios, the gradient norm before
clipping and the action std after it, averaged over the TG actions (``action_std_tg``) and over
the residuals (``action_std_residual``). ARS: its step size (as ``learning_rate``) and the std of
its parameter noise (``noise_std``)."""
RAY_CONNECT_TIMEOUT_S = 5.0
"""Most time the address of a Ray cluster may take to accept a connection [s]."""
RAY_CLIENT_PORT = 10001
"""Port of a ``ray://`` address that names none: the Ray client server's default."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class WorkerSpec:
    """Everything a worker needs to build its envs and learner (plain, picklable values)."""

    algo: Algorithm
    config: TrainerConfig
    """Hyperparameters of the learner, of ``algo``'s config class."""
    task: TaskConfig
    sim: SimConfig
    pmtg: PMTGConfig
    device: str
    seed: int
    envs_per_member: int
    """Training envs per member (ARS: 2 x directions)."""
    eval_envs_per_member: int
    """Evaluation episodes per member."""
    first_member: int
    """Index of the worker's first member in the whole population."""
    member_count: int
    """Members of this worker."""


def split_members(population: int, worker_count: int) -> list[range]:
    """Consecutive member ranges of ``worker_count`` workers, sizes differing by at most one."""
    if not 1 <= worker_count <= population:
        raise ValueError(f"workers must be between 1 and the population ({population}), got {worker_count}")
    bounds = np.linspace(0, population, worker_count + 1).round().astype(int)
    return [range(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


class MemberWorker:
    """Trains and evaluates the members of one :class:`WorkerSpec`.

    Args:
        spec: Members, envs and learner settings.
        mentors: Mentor parameters of the worker's members, ``(member_count, 5)``.
        torch_threads: Torch threads of the worker's process. One by default, in this process
            too: torch's multithreaded kernels can round differently from its single-threaded
            ones, and a member must train the same whatever the worker count.
    """

    def __init__(self, spec: WorkerSpec, mentors: np.ndarray, *, torch_threads: int = 1):
        import warp as wp

        from agile_newton.env import MentorEnv

        torch.set_num_threads(torch_threads)
        wp.config.quiet = True
        wp.config.log_level = wp.LOG_WARNING
        self.spec = spec
        self.env = MentorEnv(
            spec.member_count * spec.envs_per_member,
            population=spec.member_count,
            task=spec.task,
            device=spec.device,
            seed=spec.seed,
            first_member=spec.first_member,
            mentors=mentors,
            sim_config=spec.sim,
            pmtg_config=spec.pmtg,
        )
        self.trainer: Trainer = make_trainer(spec.algo, self.env, config=spec.config, seed=spec.seed)
        self._eval_env = None
        self._obs: torch.Tensor | None = None

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        """The learner's full state (member-first)."""
        return self.trainer.state_dict()

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a state of :meth:`state_dict` (the worker's slice of a population's state)."""
        self.trainer.load_state_dict(state)

    def load_member_state_dict(self, state: Mapping[str, Any]) -> None:
        """Copy one member's policy (a stage result) into every member of this worker."""
        self.trainer.load_member_state_dict(state)

    def member_state_dict(self, index: int) -> dict[str, Any]:
        """Policy of the worker's member ``index`` (local index)."""
        return self.trainer.member_state_dict(index)

    def copy_member(self, index: int, state: Mapping[str, Any], mentor: np.ndarray) -> None:
        """Give member ``index`` (local) another member's policy, fresh optimiser moments and ``mentor``."""
        self.trainer.load_member_state_dict(state, [index])
        mentors = self.mentors()
        mentors[index] = mentor
        self.env.set_mentors(mentors)

    def mentors(self) -> np.ndarray:
        """Mentor parameters of the worker's members, ``(member_count, 5)``."""
        return self.env.mentors.cpu().numpy()

    def gap_levels(self) -> np.ndarray:
        """Gap level of each training env (``--gap-curriculum levels``), ``(members, envs_per_member)``."""
        return self.env.gap_level.view(self.spec.member_count, -1).cpu().numpy()

    def set_gap_levels(self, levels: np.ndarray) -> None:
        """Restore the levels of :meth:`gap_levels`, before :meth:`start` (its reset draws gaps from them)."""
        levels = torch.as_tensor(np.asarray(levels), dtype=torch.int64)
        if tuple(levels.shape) != (self.spec.member_count, self.spec.envs_per_member):
            raise ValueError(
                f"gap levels of shape {tuple(levels.shape)} do not fit {self.spec.member_count} members "
                f"of {self.spec.envs_per_member} envs"
            )
        self.env.gap_level.copy_(levels.reshape(-1).to(self.env.gap_level.device))

    # ------------------------------------------------------------------ training
    def start(self, seed: int) -> None:
        """Reset the training envs with ``seed`` (before the first iteration of a run or a resume)."""
        self._obs = self.env.reset(seed=seed)

    def train_iteration(self, *, progress: float, seed: int) -> dict[str, np.ndarray]:
        """One training iteration of every member at curriculum ``progress``.

        Args:
            progress: Training progress in [0, 1] (drives the curricula).
            seed: Seed of the env reset of a learner that resets every iteration (ARS); PPO
                continues its episodes.

        Returns:
            Per-member ``train_return`` and ``train_success`` (NaN where unknown), the
            per-member figures of :meth:`~agile_newton.env.MentorEnv.episode_statistics` of the
            episodes that ended in the iteration, the :data:`LEARNING_METRICS`, and the worker's
            ``env_steps`` and ``update_s`` (the learner's update wall time [s]; NaN where it has no
            separate update, ARS).
        """
        if self._obs is None:
            raise RuntimeError("call start() before train_iteration()")
        self.env.episode_statistics()  # count only this iteration's episodes
        self.env.set_progress(progress)
        before = self.env.total_env_steps
        self._obs, metrics = self.trainer.train_iteration(self.env, self._obs, seed=seed)
        update_s = metrics["update_s"][0].item() if "update_s" in metrics else float("nan")
        unknown = np.full(self.spec.member_count, np.nan)
        return {
            **self.env.episode_statistics(),
            **{key: metrics[key].cpu().numpy() if key in metrics else unknown for key in LEARNING_METRICS},
            "train_return": metrics["return_mean"].cpu().numpy(),
            "train_success": metrics["success_rate"].cpu().numpy(),
            "env_steps": np.array(self.env.total_env_steps - before),
            "update_s": np.array(update_s),
        }

    def nonfinite(self) -> dict[str, np.ndarray]:
        """Per member, whether its learner state and its last iteration's loss held a NaN or an infinity.

        The learner state is the parameters, normaliser and optimiser; each entry is
        ``(member_count,)`` bool.
        """
        from train.checkpoint import nonfinite_members

        return {
            "state": nonfinite_members(self.trainer.state_dict(), self.spec.member_count),
            "loss": self.trainer.nonfinite_loss().cpu().numpy(),
        }

    def evaluate(self) -> dict[str, np.ndarray]:
        """Deterministic first episodes of every member on the end state of the stage's curriculum.

        The evaluation world (``eval_envs_per_member`` envs per member, one batch for all the
        worker's members) is built on the first call and reused after.

        Returns:
            Per-member ``return_mean``, ``success_rate`` and ``cleared_gap_rate``.
        """
        from agile_newton.env import MentorEnv

        spec = self.spec
        if self._eval_env is None:
            self._eval_env = MentorEnv(
                spec.member_count * spec.eval_envs_per_member,
                population=spec.member_count,
                task=final_task(spec.task),
                device=spec.device,
                seed=spec.seed + EVAL_SEED_OFFSET,
                first_member=spec.first_member,
                mentors=self.mentors(),
                sim_config=spec.sim,
                pmtg_config=spec.pmtg,
            )
        env = self._eval_env
        env.set_mentors(self.mentors())
        result = self.trainer.evaluate(env, horizon=env.max_episode_steps, seed=spec.seed + EVAL_SEED_OFFSET)
        return {key: result[key].cpu().numpy() for key in ("return_mean", "success_rate", "cleared_gap_rate")}


@contextlib.contextmanager
def _keeping_sigterm_handler() -> Iterator[None]:
    """Put back this process's SIGTERM handler after the block.

    ``ray.init`` installs its own, which ends the process at once, where a run stops after its last
    finished iteration instead.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    handler = signal.getsignal(signal.SIGTERM)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, handler if handler is not None else signal.SIG_DFL)


def _lost_worker_errors(ray) -> tuple[type[Exception], ...]:
    """Ray's errors for a worker whose process or node died (not an error raised by its code)."""
    names = ("RayActorError", "WorkerCrashedError", "NodeDiedError", "ActorUnavailableError")
    return tuple(getattr(ray.exceptions, name) for name in names if hasattr(ray.exceptions, name))


def start_local_ray(cpu_count: int) -> None:
    """Start a local Ray with ``cpu_count`` CPUs whose workers keep the priority of this process.

    Ray lowers its workers' CPU priority by default (niceness 15). Here the workers are the run
    itself: any other process beside them, a second run or the tests, would take the cores from
    them (a stage-1 run of 2 workers fell from 1,900 to 51 env steps/s beside two single-process
    runs).
    """
    import ray

    ray.init(
        num_cpus=cpu_count,
        include_dashboard=False,
        logging_level="warning",
        _system_config={"worker_niceness": 0},
    )


def _endpoint(address: str) -> tuple[str, int] | None:
    """Host and port of a ``HOST:PORT`` or ``ray://HOST[:PORT]`` address, ``None`` if it is neither."""
    client = address.startswith("ray://")
    rest = address.removeprefix("ray://").split("/", 1)[0] if client else address
    match = re.fullmatch(r"(\[[^\]]+\]|[^:/\[\]\s]+)(?::(\d{1,5}))?", rest)
    if match is None or (match.group(2) is None and not client):
        return None
    port = int(match.group(2)) if match.group(2) is not None else RAY_CLIENT_PORT
    return (match.group(1).strip("[]"), port) if 1 <= port <= 65535 else None


def check_ray_address(address: str, *, timeout_s: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """Check that a Ray cluster can answer at ``address``: its host accepts a TCP connection on its port.

    ``ray.init`` retries an address where nothing answers for minutes, logging every try; this
    tells in at most ``timeout_s``, without starting anything of Ray.

    Args:
        address: ``HOST:PORT`` (a cluster's GCS), ``ray://HOST[:PORT]`` (its client server, port
            10001 by default), ``auto`` (the cluster ``RAY_ADDRESS`` names, else the one
            ``ray start`` last started on this machine) or ``local`` (a new local Ray: nothing
            to check). An address of another scheme is left to ``ray.init``.
        timeout_s: Most time the connection may take [s].

    Raises:
        OptionError: The address is malformed, ``auto`` finds no cluster, or nothing accepts a
            connection at it (the message names ``--ray-address``).
    """
    target = address
    if address == "auto":
        target = os.environ.get("RAY_ADDRESS") or _local_cluster_address()
        if target is None:
            raise OptionError(
                "--ray-address auto: no running Ray cluster found on this machine "
                "(start one with `ray start --head`, or give its address)"
            )
    if target in ("auto", "local") or ("://" in target and not target.startswith("ray://")):
        return
    endpoint = _endpoint(target)
    if endpoint is None:
        raise OptionError(f"--ray-address {target!r} is not HOST:PORT, ray://HOST[:PORT], auto or local")
    host, port = endpoint
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        reason = f"no answer within {timeout_s:g} s" if isinstance(exc, TimeoutError) else exc.strerror or exc
        shown = address if target == address else f"{address} ({target})"
        raise OptionError(
            f"--ray-address {shown}: no Ray cluster answers at {host}:{port} ({reason})"
        ) from None


def _local_cluster_address() -> str | None:
    """The ``HOST:PORT`` that ``ray.init(address="auto")`` connects to.

    ``None`` if it finds no cluster; ``"auto"`` (left to ``ray.init``) where this Ray does not tell.
    """
    try:
        from ray._private.services import canonicalize_bootstrap_address
    except ImportError:
        return "auto"
    try:
        return canonicalize_bootstrap_address("auto")
    except ConnectionError:
        return None
    except Exception:  # an internal of Ray that may change: let ray.init find the cluster
        return "auto"


def connect_ray(address: str) -> None:
    """``ray.init`` on the cluster at ``address`` (:func:`check_ray_address` first).

    Raises:
        OptionError: Nothing answers at ``address``, or Ray cannot connect to a cluster there.
    """
    import ray

    check_ray_address(address)
    try:
        ray.init(address=address, logging_level="warning")
    except ConnectionError as exc:
        raise OptionError(f"--ray-address {address}: {exc}") from None


class WorkerGroup:
    """The workers of one stage: in this process (one worker) or as Ray actors (several).

    Args:
        spec: Settings shared by every worker (``first_member`` and ``member_count`` are set per
            worker from ``population``).
        population: Members of the whole stage.
        mentors: Mentor parameters of every member, ``(population, 5)``.
        worker_count: Number of workers; the members are split as evenly as possible.
        ray_address: Address of an existing Ray cluster to run the workers on; ``None`` starts a
            local Ray with ``worker_count`` CPUs (only when ``worker_count > 1``).
    """

    def __init__(
        self,
        spec: WorkerSpec,
        *,
        population: int,
        mentors: np.ndarray,
        worker_count: int = 1,
        ray_address: str | None = None,
    ):
        self.ranges = split_members(population, worker_count)
        self._started_ray = False
        specs = [dataclasses.replace(spec, first_member=r.start, member_count=len(r)) for r in self.ranges]
        mentors = np.asarray(mentors, dtype=np.float32)
        if worker_count == 1 and ray_address is None:
            self._ray = None
            self.workers: list[Any] = [MemberWorker(specs[0], mentors)]
            return
        import ray

        self._ray = ray
        if not ray.is_initialized():
            with _keeping_sigterm_handler():
                if ray_address is None:
                    start_local_ray(worker_count)
                else:
                    connect_ray(ray_address)
            self._started_ray = True
        remote = ray.remote(num_cpus=1)(MemberWorker)
        self.workers = [
            remote.remote(s, mentors[r.start : r.stop]) for s, r in zip(specs, self.ranges, strict=True)
        ]

    def call(self, method: str, *args, **kwargs) -> list[Any]:
        """Call ``method`` on every worker at once; the results in worker (member) order.

        Raises:
            WorkerLostError: A worker's process died (SIGKILL, out of memory, its node lost).
        """
        if self._ray is None:
            return [getattr(w, method)(*args, **kwargs) for w in self.workers]
        return self._get([getattr(w, method).remote(*args, **kwargs) for w in self.workers], self.ranges)

    def call_member(self, member: int, method: str, *args) -> Any:
        """Call ``method(local_index, *args)`` on the worker that owns ``member``.

        Raises:
            WorkerLostError: The worker's process died.
        """
        for worker, members in zip(self.workers, self.ranges, strict=True):
            if member in members:
                if self._ray is None:
                    return getattr(worker, method)(member - members.start, *args)
                ref = getattr(worker, method).remote(member - members.start, *args)
                return self._get([ref], [members])[0]
        raise IndexError(f"no worker owns member {member}")

    def _get(self, refs: list[Any], ranges: Sequence[range]) -> list[Any]:
        """``ray.get(refs)`` (one per worker of ``ranges``); a lost worker raises :class:`WorkerLostError`."""
        lost_errors = _lost_worker_errors(self._ray)
        try:
            return self._ray.get(refs)
        except lost_errors as exc:
            ready, _ = self._ray.wait(refs, num_returns=len(refs), timeout=1.0)
            members = []
            for ref, member_range in zip(refs, ranges, strict=True):
                if any(ref == r for r in ready):
                    try:
                        self._ray.get(ref)
                    except lost_errors:
                        members.extend(member_range)
                    except Exception:  # another worker's own error: not a lost worker
                        pass
            who = f"member(s) {members}" if members else "its member(s)"
            reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise WorkerLostError(f"the worker of {who} died ({type(exc).__name__}: {reason})") from None

    def call_per_member(self, method: str, values: np.ndarray) -> list[Any]:
        """Call ``method(values[members])`` on every worker with the slice of its members (member-first)."""
        values = np.asarray(values)
        if self._ray is None:
            return [getattr(self.workers[0], method)(values)]
        workers = zip(self.workers, self.ranges, strict=True)
        refs = [getattr(w, method).remote(values[r.start : r.stop]) for w, r in workers]
        return self._get(refs, self.ranges)

    def per_member(self, results: Sequence[Mapping[str, np.ndarray]], key: str) -> np.ndarray:
        """Join the per-member arrays ``key`` of every worker's result into one ``(population,)`` array."""
        return np.concatenate([np.atleast_1d(r[key]) for r in results])

    def state_dict(self) -> dict[str, Any]:
        """The learners' state of the whole population (as one worker would hold it)."""
        return concat_member_states(self.call("state_dict"))

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Split a whole population's learner state over the workers."""
        if self._ray is None:
            self.workers[0].load_state_dict(state)
            return
        self._get(
            [
                w.load_state_dict.remote(slice_member_state(state, r))
                for w, r in zip(self.workers, self.ranges, strict=True)
            ],
            self.ranges,
        )

    def close(self) -> None:
        """Stop the actors (and the local Ray this group started)."""
        if self._ray is None:
            return
        for worker in self.workers:
            self._ray.kill(worker)
        self.workers = []
        if self._started_ray:
            self._ray.shutdown()
            self._started_ray = False
