"""Crash-safe checkpoint files: written to a temporary file, then renamed into place.

Checkpoints hold plain data only (tensors, numbers, strings, lists, tuples and dicts) and are
read with ``torch.load(weights_only=True)``: a file that needs anything else to unpickle (a
crafted pickle, or a NumPy array) is refused, and nothing of it runs. :func:`save` stores NumPy
arrays as tensors and paths as strings.

A training state can be saved with one file per member (:func:`save` with ``per_member``): its
main file then holds everything else and names the member files, which :func:`load` joins back.
Each file stays small (one PPO member of the paper's networks with its optimiser: 3.3 MB), so the
state of a running stage can be kept in a repository that takes small files only.

A stage's files also record the revision of the code that wrote them (:mod:`train.provenance`);
:func:`recorded_code` reads it back, and files of older versions, which have none, load as before.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import pickle
import re
import secrets
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agile_newton.learn import concat_member_states, slice_member_state
from train.errors import CheckpointError, OutputError
from train.provenance import CODE_KEY

__all__ = [
    "CheckpointError",
    "OutputError",
    "RENAMED_COLUMNS",
    "RENAMED_FIELDS",
    "check_writable",
    "current_names",
    "interrupts_held",
    "load",
    "nonfinite_entries",
    "nonfinite_members",
    "plain",
    "recorded_code",
    "remove_temporaries",
    "save",
    "save_json",
    "save_text",
    "write_failure",
    "writing",
]

_TMP_SUFFIX = ".tmp"
_MEMBER_FILES = "member_files"
RENAMED_FIELDS = {"task": "course"}
"""Fields whose name older versions used for a course name (a string), and their name now."""
RENAMED_COLUMNS = {"checkpoint_rate": "mentor_target_rate"}
"""Columns of the ``metrics.csv`` of older versions (as in ``results/``), and their name now."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_failure(path: str | Path, exc: OSError) -> OutputError:
    """The :class:`OutputError` of a write to ``path`` that failed with ``exc``: reason, free space."""
    path = Path(path)
    directory = next((p for p in (path.parent, *path.parents) if p.is_dir()), None)
    try:
        free = f"{shutil.disk_usage(directory).free / 1e6:.1f} MB free there" if directory else "no directory"
    except OSError:
        free = "its free space unknown"
    reason = exc.strerror or str(exc) or type(exc).__name__
    return OutputError(f"cannot write {path}: {reason} ({free})")


@contextlib.contextmanager
def writing(path: str | Path) -> Iterator[None]:
    """Turn an ``OSError`` of the ``with`` block, a write to ``path``, into :func:`write_failure`'s error.

    ``torch.save`` reports a failed write (a full disk) as a ``RuntimeError`` of its zip writer
    raised while handling the ``OSError``: that one counts as the ``OSError`` too.
    """
    try:
        yield
    except OutputError:
        raise
    except OSError as exc:
        raise write_failure(path, exc) from exc
    except RuntimeError as exc:
        cause = _os_error_in(exc)
        if cause is None:
            raise
        raise write_failure(path, cause) from exc


def _os_error_in(exc: BaseException) -> OSError | None:
    """The ``OSError`` among the exceptions ``exc`` was raised from or while handling, if any."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, OSError):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


@contextlib.contextmanager
def interrupts_held() -> Iterator[None]:
    """Hold Ctrl-C (SIGINT) and SIGTERM until the ``with`` block ends, then deliver them.

    A save is then never cut in the middle by the interrupt that stops a run (whose handler raises
    ``KeyboardInterrupt``, :func:`train.errors.exit_on_error`): it completes, and the interrupt
    comes right after. Only the main thread installs signal handlers; elsewhere this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    signals = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, lambda signum, frame: received.append(signum)) for s in signals}
    try:
        yield
    finally:
        for s, handler in previous.items():
            if handler is not None:  # None: a handler not installed from Python, left as it is
                signal.signal(s, handler)
        if received:
            signal.raise_signal(received[0])


def _atomic_write(path: Path, write) -> None:
    """Write ``path`` through ``write(file)`` into a temporary file renamed into place.

    Raises:
        OutputError: The write failed (a full disk, a read-only directory, ...); nothing of it is left.
    """
    tmp = None
    try:
        with writing(path):
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=_TMP_SUFFIX, dir=path.parent)
            os.chmod(tmp, 0o666 & ~_umask())  # the permissions of a plainly created file, not mkstemp's 0600
            with os.fdopen(fd, "wb") as f:
                write(f)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
    except BaseException:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        raise


def remove_temporaries(directory: str | Path) -> list[Path]:
    """Delete what killed saves left in ``directory`` (the ``.<name>.<random>.tmp`` files of :func:`save`).

    Returns:
        The files removed.
    """
    directory = Path(directory)
    if not directory.is_dir():
        return []
    removed = []
    for tmp in directory.glob(f".*{_TMP_SUFFIX}"):
        if tmp.is_file() and re.fullmatch(rf"\..+\.[^.]+{re.escape(_TMP_SUFFIX)}", tmp.name):
            tmp.unlink()
            removed.append(tmp)
    return removed


def check_writable(directory: str | Path, *, what: str = "output directory") -> None:
    """Create ``directory`` if needed and check a file can be written in it.

    Raises:
        OutputError: It cannot be created or written (read-only, not a directory, ...).
    """
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-check.", suffix=_TMP_SUFFIX, dir=directory)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"cannot write to the {what} {directory}: {exc.strerror or exc}") from None


def plain(obj: Any) -> Any:
    """``obj`` with NumPy arrays as tensors, NumPy scalars as Python numbers and paths as strings."""
    if isinstance(obj, np.ndarray):
        return torch.from_numpy(np.array(obj))
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, Mapping):
        return {key: plain(value) for key, value in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(plain(value) for value in obj)
    return obj


def save(obj: Any, path: str | Path, *, per_member: str | None = None, population: int | None = None) -> None:
    """Save ``obj`` (as :func:`plain` data) with :func:`torch.save` atomically.

    A crash leaves the old file or none, and at worst a ``.tmp`` file (see :func:`remove_temporaries`).

    Args:
        obj: What to save.
        path: The file.
        per_member: Key of a member-first entry of ``obj`` (a dict) to store one file per member:
            ``<stem>.<tag>.member<i>.pt`` beside ``path``, where ``path`` holds the rest of ``obj``
            and the member files' names. The member files are written first, then ``path``, then
            the member files of earlier saves are removed, so a crash at any point leaves ``path``
            naming a complete set of one save; a save that fails removes the files it wrote.
        population: Number of members of ``obj[per_member]`` (with ``per_member``).

    Raises:
        OutputError: A file could not be written (:func:`write_failure`); the previous save is
            left as it was and nothing of this one remains.
    """
    with interrupts_held():
        _save(plain(obj), Path(path), per_member=per_member, population=population)


def _save(data: Any, path: Path, *, per_member: str | None, population: int | None) -> None:
    if per_member is not None:
        if population is None or population < 1:
            raise ValueError(f"per_member needs the population (>= 1), got {population}")
        sizes = {tuple(t.shape[:1]) for _, t in _tensors(data[per_member])}
        if sizes != {(population,)}:
            raise ValueError(
                f"obj[{per_member!r}] is not member-first for {population} members "
                f"(leading sizes {sorted(sizes)})"
            )
        tag = secrets.token_hex(4)
        names = [f"{path.stem}.{tag}.member{i}.pt" for i in range(population)]
        try:
            for i, name in enumerate(names):
                member_state = slice_member_state(data[per_member], range(i, i + 1))
                part = {"tag": tag, "member": i, per_member: member_state}
                _atomic_write(path.parent / name, lambda f, part=part: torch.save(part, f))
            data = {key: value for key, value in data.items() if key != per_member}
            data[_MEMBER_FILES] = {"key": per_member, "tag": tag, "names": names}
            _atomic_write(path, lambda f: torch.save(data, f))
        except Exception:  # an error before the main file was replaced: it names the previous set
            for name in names:
                (path.parent / name).unlink(missing_ok=True)
            raise
    else:
        _atomic_write(path, lambda f: torch.save(data, f))
    if per_member is not None:
        for stale in _member_files(path):
            if stale.name not in names:
                stale.unlink()


def _member_files(path: Path) -> list[Path]:
    """The member files of every save of ``path`` that are in its directory."""
    pattern = re.compile(rf"{re.escape(path.stem)}\.[0-9a-f]{{8}}\.member\d+\.pt")
    return sorted(p for p in path.parent.glob(f"{path.stem}.*.member*.pt") if pattern.fullmatch(p.name))


def save_json(obj: Any, path: str | Path) -> None:
    """Write ``obj`` as indented JSON atomically."""
    with interrupts_held():
        _atomic_write(Path(path), lambda f: f.write((json.dumps(obj, indent=2, default=str) + "\n").encode()))


def save_text(text: str, path: str | Path) -> None:
    """Write ``text`` (a CSV table, say) to ``path`` atomically."""
    with interrupts_held():
        _atomic_write(Path(path), lambda f: f.write(text.encode()))


def load(path: str | Path, *, what: str = "checkpoint") -> Any:
    """Load a file written by :func:`save`, with ``torch.load(weights_only=True)``.

    Its member files (a save with ``per_member``) are joined back into one entry.

    Raises:
        CheckpointError: The file or one of its member files is missing, cannot be read (corrupt
            or truncated), or needs more than plain data to load (unsafe: it is refused before
            anything of it runs); or its member files belong to another save.
    """
    data = _load_file(Path(path), what=what)
    if isinstance(data, dict) and _MEMBER_FILES in data:
        data = _join_members(Path(path), data, what=what)
    return current_names(data)


def _join_members(path: Path, data: dict, *, what: str) -> dict:
    """``data`` (the main file of a save with ``per_member``) with its member files joined in."""
    index = data.pop(_MEMBER_FILES)
    try:
        key, tag, names = index["key"], index["tag"], list(index["names"])
    except (TypeError, KeyError) as exc:
        raise CheckpointError(f"{what} {path}: its list of member files is malformed ({exc})") from None
    parts = []
    for i, name in enumerate(names):
        if not isinstance(name, str) or Path(name).name != name:
            raise CheckpointError(f"{what} {path} names a member file outside its directory: {name!r}")
        member_path = path.parent / name
        if not member_path.is_file():
            raise CheckpointError(
                f"{what} {path} needs its member file {name}, which is missing: copy every "
                f"{path.stem}.*.member*.pt file that is beside it along with it"
            )
        part = _load_file(member_path, what=f"member file of {path}")
        if not isinstance(part, dict) or part.get("tag") != tag or part.get("member") != i or key not in part:
            raise CheckpointError(f"{what} {path}: {name} belongs to another save (tag or member differ)")
        parts.append(part[key])
    try:
        data[key] = concat_member_states(parts)
    except (RuntimeError, ValueError) as exc:
        raise CheckpointError(f"{what} {path}: its member files do not fit together ({exc})") from None
    return data


def _load_file(path: Path, *, what: str) -> Any:
    """One file written by :func:`save`, read with ``torch.load(weights_only=True)``."""
    if not path.is_file():
        raise CheckpointError(f"{what} not found: {path}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        text = str(exc)
        unsafe = re.search(r"Unsupported global: GLOBAL (\S+)", text)
        if unsafe:
            raise CheckpointError(
                f"{what} {path} is not plain data (it refers to {unsafe.group(1)}); "
                "refused without running any of it"
            ) from None
        detail = re.search(r"WeightsUnpickler error: \s*(.+)", text)
        reason = detail.group(1).strip() if detail else text.splitlines()[0] if text else ""
        raise CheckpointError(f"{what} {path} is corrupt or unreadable (UnpicklingError: {reason})") from None
    except Exception as exc:  # torch raises many types for a damaged file
        reason = (str(exc).splitlines() or [""])[0]
        raise CheckpointError(
            f"{what} {path} is corrupt or unreadable ({type(exc).__name__}: {reason})"
        ) from exc


def current_names(saved: Any) -> Any:
    """``saved`` with the field names of older versions translated (:data:`RENAMED_FIELDS`).

    ``saved`` is a stage result, a training state or the options a run saved; the names are
    translated in its saved options (``"args"``) too. The one place that knows the old names;
    anything but a dict is returned as it is.

    Only a field holding a string is renamed: ``config.json``'s ``"task"`` is the task config, a dict.
    """
    if not isinstance(saved, dict):
        return saved
    out = {
        RENAMED_FIELDS.get(key, key) if isinstance(value, str) and key in RENAMED_FIELDS else key: value
        for key, value in saved.items()
    }
    if isinstance(out.get("args"), dict):
        out["args"] = current_names(out["args"])
    return out


def recorded_code(path: str | Path) -> dict | None:
    """The code revision (:func:`train.provenance.code_revision`) a stage file records.

    Read from the file's own :data:`~train.provenance.CODE_KEY` entry (its main file only, for a
    save with ``per_member``), else from the ``config.json`` beside it. Files of older versions
    (as in ``results/``) record none.

    Args:
        path: A ``best.pt`` or ``last.pt`` file.

    Returns:
        The revision, or ``None`` where neither file records one.

    Raises:
        CheckpointError: The file is missing, unreadable or unsafe (as for :func:`load`).
    """
    path = Path(path)
    data = _load_file(path, what="checkpoint")
    if isinstance(data, dict) and isinstance(data.get(CODE_KEY), dict):
        return data[CODE_KEY]
    try:
        config = json.loads((path.parent / "config.json").read_text())
    except (OSError, ValueError):
        return None
    code = config.get(CODE_KEY) if isinstance(config, dict) else None
    return code if isinstance(code, dict) else None


def _tensors(obj: Any, prefix: str = ""):
    if isinstance(obj, torch.Tensor):
        yield prefix, obj
    elif isinstance(obj, Mapping):
        for key, value in obj.items():
            yield from _tensors(value, f"{prefix}.{key}" if prefix else str(key))
    elif isinstance(obj, (list, tuple)):
        for i, value in enumerate(obj):
            yield from _tensors(value, f"{prefix}.{i}" if prefix else str(i))


def nonfinite_entries(obj: Any) -> list[str]:
    """Names (dotted paths) of the floating-point tensors in ``obj`` holding a NaN or an infinity."""
    return [
        name
        for name, t in _tensors(obj)
        if t.is_floating_point() and not bool(torch.isfinite(t).all())
    ]


def nonfinite_members(state: Any, population: int) -> np.ndarray:
    """Which members of a member-first trainer state hold a non-finite tensor, ``(population,)`` bool."""
    bad = torch.zeros(population, dtype=torch.bool)
    for _, t in _tensors(state):
        if t.is_floating_point() and t.dim() >= 1 and t.shape[0] == population and t.numel():
            # the largest magnitude is NaN or infinite exactly where an entry is: one vectorised
            # reduction, several times faster on the CPU than an elementwise isfinite
            bad |= ~(t.reshape(population, -1).abs().amax(dim=1) < math.inf).cpu()
    return bad.numpy()
