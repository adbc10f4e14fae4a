"""The saved state of an open-loop search (``train.gait_search``, ``train.leap_search``) and its resume.

A search writes ``OUT/search_state.json`` atomically after every generation: its options, the
algorithm's whole state (:meth:`agile_newton.search.algorithm.SearchAlgorithm.state_dict`: the
search distribution, the archive, the random generators, the generation index, the rows so far),
the env steps and the wall time so far, and whether the search is finished. ``OUT/generations.csv``
is rewritten with it. ``--resume`` rebuilds the algorithm from the file and goes on with the next
generation; the programs and rows it ends with are those of a search that was never stopped (but
for the wall time).

One process writes an output directory at a time (:func:`train.run_lock.hold_output`). A
directory that holds a search (``best.json`` or the state file) is refused without ``--resume``;
``--resume`` refuses options that differ from the saved ones (naming them), but for
:data:`FREE_OPTIONS`; on a finished search it reports the saved result and runs nothing.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import json
from collections.abc import Iterator
from pathlib import Path

from agile_newton.errors import OptionError
from agile_newton.search.algorithm import SearchAlgorithm, algorithm_from_state
from train import checkpoint as ckpt
from train import run_lock
from train.errors import CheckpointError

__all__ = [
    "FREE_OPTIONS",
    "RESULT_FILE",
    "ROWS_FILE",
    "STATE_FILE",
    "Saved",
    "hold",
    "options_of",
    "save",
    "write_rows",
]

STATE_FILE = "search_state.json"
"""The state file in a search's output directory."""
RESULT_FILE = "best.json"
"""A finished search's result."""
ROWS_FILE = "generations.csv"
"""One row per generation."""
FREE_OPTIONS = ("resume", "json", "device")
"""Options a resume may change: they do not change what the search computes (``device`` may change
the last bits of its floats)."""
_VERSION = 1


@dataclasses.dataclass
class Saved:
    """What ``--resume`` found in a search's output directory.

    Attributes:
        algorithm: The algorithm as the last finished generation left it.
        env_steps: Env steps so far.
        wall_s: Wall time so far [s].
        finished: Whether the search wrote its result (``result``).
        result: The finished search's ``best.json``, else ``None``.
    """

    algorithm: SearchAlgorithm
    env_steps: int
    wall_s: float
    finished: bool
    result: dict | None


def options_of(args) -> dict:
    """A search's options as plain data (``Args``, a dataclass), without ``--resume``."""
    plain = json.loads(json.dumps(dataclasses.asdict(args), default=str))
    plain.pop("resume", None)
    return plain


@contextlib.contextmanager
def hold(out: Path, *, resume: bool, options: dict, defaults: dict | None = None) -> Iterator[Saved | None]:
    """Hold the output directory ``out`` of a search for the ``with`` block; the saved state, if any.

    Args:
        out: The output directory (created if needed).
        resume: ``--resume``: take the saved state. Without it, a directory that holds a search is
            refused.
        options: The search's options (:func:`options_of`), compared with the saved ones.
        defaults: The options' defaults (:func:`options_of` of the default ``Args``): an option that
            a saved search does not record (one added since, in a nested option too) counts as its
            default there.

    Yields:
        The saved state of ``out`` with ``resume`` (``None`` where none was saved: the search starts
        anew), else ``None``.

    Raises:
        OutputError: ``out`` cannot be written.
        RunLockedError: Another process writes ``out``.
        OptionError: ``out`` holds a search and ``resume`` is off; or a resumed option differs.
        CheckpointError: The state file is unreadable or not a search state.
    """
    out = Path(out)
    ckpt.check_writable(out)
    with run_lock.hold_output(out):
        ckpt.remove_temporaries(out)
        held = [name for name in (RESULT_FILE, STATE_FILE) if (out / name).exists()]
        if not resume:
            if held:
                raise OptionError(
                    f"{out} holds a search already ({', '.join(held)}): --resume goes on with it "
                    "(or reports its result), or choose another --out"
                )
            yield None
            return
        yield (
            _load(out, options, defaults or {}) if (out / STATE_FILE).exists() else _nothing_saved(out, held)
        )


def _nothing_saved(out: Path, held: list[str]) -> None:
    if held:  # a best.json of a search of an older version, which saved no state
        raise OptionError(f"{out} holds a result ({RESULT_FILE}) but no {STATE_FILE} to resume from")
    return None


def _load(out: Path, options: dict, defaults: dict) -> Saved:
    path = out / STATE_FILE
    try:
        state = json.loads(path.read_text())
    except OSError as exc:
        raise CheckpointError(f"cannot read {path}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise CheckpointError(f"search state {path} is corrupt ({exc})") from None
    if not isinstance(state, dict) or state.get("version") != _VERSION or "algorithm" not in state:
        raise CheckpointError(f"{path} is not a search state of this version")
    _check_options(path, state.get("options", {}), options, defaults)
    try:
        algorithm = algorithm_from_state(state["algorithm"])
    except ValueError as exc:
        raise CheckpointError(f"search state {path}: {exc}") from None
    result = None
    if state.get("finished"):
        try:
            result = json.loads((out / RESULT_FILE).read_text())
        except (OSError, ValueError):
            state["finished"] = False  # the result was lost: run the final evaluation again
    return Saved(
        algorithm=algorithm,
        env_steps=int(state.get("env_steps", 0)),
        wall_s=float(state.get("wall_s", 0.0)),
        finished=bool(state.get("finished")),
        result=result,
    )


def _with_defaults(saved: dict, defaults: dict) -> dict:
    """``saved`` with the ``defaults`` of what it does not record, in nested options too."""
    merged = {**defaults, **saved}
    for key, value in saved.items():
        if isinstance(value, dict) and isinstance(defaults.get(key), dict):
            merged[key] = _with_defaults(value, defaults[key])
    return merged


def _check_options(path: Path, saved: dict, options: dict, defaults: dict) -> None:
    saved = _with_defaults(saved, defaults)
    differ = [
        key
        for key in sorted(set(saved) | set(options))
        if key not in FREE_OPTIONS and saved.get(key) != options.get(key)
    ]
    if differ:
        shown = "; ".join(
            f"--{key.replace('_', '-')} {options.get(key)!r} (saved {saved.get(key)!r})" for key in differ
        )
        raise OptionError(f"--resume: options differ from those of the search in {path.parent}: {shown}")


def save(
    out: Path,
    algorithm: SearchAlgorithm,
    *,
    options: dict,
    env_steps: int,
    wall_s: float,
    finished: bool = False,
) -> None:
    """Write the state file and the rows of ``out`` atomically (the rows first)."""
    write_rows(out, algorithm.rows)
    state = {
        "version": _VERSION,
        "options": options,
        "algorithm": algorithm.state_dict(),
        "env_steps": int(env_steps),
        "wall_s": float(wall_s),
        "finished": bool(finished),
    }
    ckpt.save_json(state, Path(out) / STATE_FILE)


def write_rows(out: Path, rows: list[dict]) -> None:
    """Write ``OUT/generations.csv`` atomically, one row per generation (nothing without rows)."""
    if not rows:
        return
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    ckpt.save_text(text.getvalue(), Path(out) / ROWS_FILE)
