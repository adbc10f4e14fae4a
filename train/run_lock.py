"""One writer per run directory: operating-system file locks on a run and on each of its stages.

A stage that trains holds its stage directory (``RUN_DIR/stage_<s>/``) exclusively and its run
directory shared; the pipeline holds the run directory exclusively. So two processes never write
the same stage, a pipeline never runs beside anything else on its run directory, and different
stages of one run directory (stage 1 and the baseline, say) may train side by side.

The locks are ``flock`` locks on a ``.lock`` file in the directory: the operating system
releases them when their process ends, however it ends (a crash or a SIGKILL leaves no stale
lock behind). The exclusive holder writes its process id into the file, which the refusal of a
second writer names. Only the process that trains writes a run's files: Ray workers return
their states and results to it, so its locks cover their writes too. Holding a lock this
process already holds (the pipeline's stages) is a no-op.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from train.errors import OutputError, RunLockedError

__all__ = ["LOCK_FILE", "RunLockedError", "hold_output", "hold_run", "hold_stage"]

LOCK_FILE = ".lock"
"""Name of the lock file in a run or stage directory."""

_WAIT = "wait for it to end or choose another --run-dir"
_held: dict[Path, tuple[int, bool]] = {}
"""Locks this process holds: directory -> (file descriptor, exclusive)."""


def _holder(directory: Path) -> str:
    """``"process <pid>"`` as the lock file of ``directory`` names it, else ``"another process"``."""
    try:
        pid = int((directory / LOCK_FILE).read_text().strip())
    except (OSError, ValueError):
        return "another process"
    return f"process {pid}"


def _stage_holders(run_dir: Path) -> str:
    """The holders of the stage locks under ``run_dir`` (what keeps a pipeline from its run)."""
    holders = []
    for stage_dir in sorted(p.parent for p in run_dir.glob(f"stage_*/{LOCK_FILE}")):
        if _held_exclusively(stage_dir):
            holders.append(f"{_holder(stage_dir)} ({stage_dir.name})")
    return ", ".join(holders) or "another process"


def _held_exclusively(directory: Path) -> bool:
    """Whether another process holds the lock of ``directory`` exclusively (a shared one is refused)."""
    try:
        fd = os.open(directory / LOCK_FILE, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)
    return False


@contextlib.contextmanager
def _lock(directory: Path, *, exclusive: bool, refusal) -> Iterator[None]:
    """Hold the lock of ``directory`` (created if needed) for the ``with`` block.

    Args:
        directory: The run or stage directory.
        exclusive: An exclusive lock (one holder), else a shared one.
        refusal: Called with nothing when the lock is held elsewhere; returns the error to raise.

    Raises:
        OutputError: The directory or its lock file cannot be created.
    """
    key = directory.resolve()
    if key in _held and (_held[key][1] or not exclusive):
        yield  # this process holds it already (the pipeline's stages)
        return
    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd = os.open(directory / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise OutputError(f"cannot write to the run directory {directory}: {exc.strerror or exc}") from None
    try:
        try:
            fcntl.flock(fd, (fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH) | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            raise refusal() from None
        if exclusive:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
        previous = _held.get(key)
        _held[key] = (fd, exclusive)
        try:
            yield
        finally:
            if previous is None:
                del _held[key]
            else:
                _held[key] = previous
    finally:
        os.close(fd)  # releases the lock


@contextlib.contextmanager
def hold_run(run_dir: str | Path) -> Iterator[None]:
    """Hold ``run_dir`` exclusively (the pipeline): nothing else may train in it meanwhile.

    Raises:
        RunLockedError: Another process trains in ``run_dir`` (a pipeline or a stage); the message
            names its process id.
    """
    run_dir = Path(run_dir)

    def refusal() -> RunLockedError:
        holder = _holder(run_dir) if _held_exclusively(run_dir) else _stage_holders(run_dir)
        return RunLockedError(f"{run_dir} is in use by {holder}; {_WAIT}")

    with _lock(run_dir, exclusive=True, refusal=refusal):
        yield


@contextlib.contextmanager
def hold_stage(run_dir: str | Path, stage: str) -> Iterator[None]:
    """Hold ``RUN_DIR/stage_<stage>`` exclusively and ``run_dir`` shared while the stage trains.

    Raises:
        RunLockedError: Another process trains this stage, or a pipeline runs in ``run_dir``; the
            message names its process id.
    """
    run_dir = Path(run_dir)
    stage_dir = run_dir / f"stage_{stage}"

    def run_refusal() -> RunLockedError:
        return RunLockedError(
            f"{run_dir} is in use by {_holder(run_dir)} (a pipeline); {_WAIT}"
        )

    def stage_refusal() -> RunLockedError:
        return RunLockedError(
            f"{stage_dir} is in use by {_holder(stage_dir)}, which trains it; {_WAIT}"
        )

    with _lock(run_dir, exclusive=False, refusal=run_refusal), _lock(
        stage_dir, exclusive=True, refusal=stage_refusal
    ):
        yield


@contextlib.contextmanager
def hold_output(directory: str | Path, *, option: str = "--out") -> Iterator[None]:
    """Hold an output directory (a search's) exclusively: one writer of its files at a time.

    Args:
        directory: The directory.
        option: The option that names it, for the refusal's advice.

    Raises:
        RunLockedError: Another process writes ``directory``; the message names its process id.
    """
    directory = Path(directory)

    def refusal() -> RunLockedError:
        return RunLockedError(
            f"{directory} is in use by {_holder(directory)}; wait for it to end or choose another {option}"
        )

    with _lock(directory, exclusive=True, refusal=refusal):
        yield
