"""Errors the command-line tools report as one ``error:`` line and exit status 2.

:func:`exit_on_error` is the one place that reports them.

Only these are reported that way: anything else (a bug, an unexpected library error) keeps its
traceback.
"""

from __future__ import annotations

import contextlib
import shlex
import signal
import sys
import threading
from collections.abc import Iterator

from tqdm import tqdm

from agile_newton.errors import CheckpointError, UserError

INPUT_ERRORS: tuple[type[Exception], ...] = (ValueError, OSError)
"""What the tools that run a stage result report as one line: a ``ValueError`` (a
:class:`CheckpointError` is one, and the library raises them for values it cannot use) or an
``OSError`` (a file that cannot be read or written)."""


__all__ = [
    "INPUT_ERRORS",
    "CheckpointError",
    "OutputError",
    "RunLockedError",
    "RunStopped",
    "TrainingError",
    "UserError",
    "WorkerLostError",
    "close_progress_bars",
    "exit_on_error",
    "resume_hint",
]


class OutputError(UserError, OSError):
    """An output file or directory cannot be written."""


class TrainingError(UserError, RuntimeError):
    """Training cannot go on (its loss or parameters became non-finite)."""


class RunLockedError(UserError, RuntimeError):
    """Another process trains in the run directory (:mod:`train.run_lock`)."""


class WorkerLostError(UserError, RuntimeError):
    """A worker process of a run died (SIGKILL, out of memory, its machine lost)."""


class RunStopped(UserError, RuntimeError):
    """A run stopped part-way through no fault of its options: a save failed, or a worker was lost.

    Args:
        message: What happened and what the run kept.
        resumable: Whether a complete save is there to resume from; :func:`exit_on_error` then
            prints the command line that resumes the run.
    """

    def __init__(self, message: str, *, resumable: bool):
        super().__init__(message)
        self.resumable = resumable


def resume_hint(module: str, argv: list[str] | None) -> str:
    """The command line that resumes an interrupted run of ``python -m <module> <argv>``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--resume" not in argv:
        argv.append("--resume")
    return f"resume with: python -m {module} {shlex.join(argv)}"


def close_progress_bars() -> None:
    """End the progress bars an error or Ctrl-C left open, so that its message gets a line of its own."""
    for bar in list(getattr(tqdm, "_instances", ())):
        bar.close()


@contextlib.contextmanager
def exit_on_error(
    *,
    catch: tuple[type[Exception], ...] = (UserError,),
    resume: str | None = None,
    argv: list[str] | None = None,
) -> Iterator[None]:
    """Report what the ``with`` block raises the way every command-line tool does.

    Args:
        catch: Errors reported as one ``error: <message>`` line on stderr, exit status 2; a
            resumable :class:`RunStopped` of a tool with ``resume`` is followed by the line that
            resumes it.
        resume: Module of a tool that can resume an interrupted run (``"train.stage"``): Ctrl-C,
            or a SIGTERM (``kill``, a job scheduler; a process started in the background of a
            script ignores Ctrl-C's SIGINT), then prints the command line that resumes it
            (:func:`resume_hint`) instead of a traceback, exit status 130. ``None`` leaves both
            as they are.
        argv: The tool's arguments for the resume hint (``None``: ``sys.argv[1:]``).

    Raises:
        SystemExit: With status 2 or 130, as above.
    """
    previous = None
    if resume is not None and threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        yield
    except catch as exc:
        close_progress_bars()
        print(f"error: {exc}", file=sys.stderr)
        if resume is not None and isinstance(exc, RunStopped) and exc.resumable:
            print(resume_hint(resume, argv), file=sys.stderr)
        raise SystemExit(2) from None
    except KeyboardInterrupt:
        if resume is None:
            raise
        close_progress_bars()
        print(f"interrupted; {resume_hint(resume, argv)}", file=sys.stderr)
        raise SystemExit(130) from None
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _interrupt(signum: int, frame: object) -> None:
    """Turn a SIGTERM into the ``KeyboardInterrupt`` of Ctrl-C."""
    raise KeyboardInterrupt
