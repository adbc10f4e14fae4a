"""Crash-safe checkpoint files: written to a temporary file, then renamed into place.

Checkpoints hold plain data only (tensors, numbers, strings, lists, tuples and dicts) and are
read with ``torch.load(weights_only=True)``: a file that needs anything else to unpickle (a
crafted pickle, or a NumPy array) is refused, and nothing of it runs. :func:`save` stores NumPy
arrays as tensors and paths as strings.
"""

from __future__ import annotations

import json
import os
import pickle
import re
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from train.errors import CheckpointError, OutputError

__all__ = [
    "CheckpointError",
    "OutputError",
    "RENAMED_COLUMNS",
    "RENAMED_FIELDS",
    "check_writable",
    "current_names",
    "load",
    "nonfinite_entries",
    "nonfinite_members",
    "plain",
    "remove_temporaries",
    "save",
    "save_json",
]

_TMP_SUFFIX = ".tmp"
RENAMED_FIELDS = {"task": "course"}
"""Fields whose name older versions used for a course name (a string), and their name now."""
RENAMED_COLUMNS = {"checkpoint_rate": "mentor_target_rate"}
"""Columns of the ``metrics.csv`` of older versions (as in ``results/``), and their name now."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _atomic_write(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=_TMP_SUFFIX, dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # the permissions of a plainly created file, not mkstemp's 0600
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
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


def save(obj: Any, path: str | Path) -> None:
    """Save ``obj`` (as :func:`plain` data) with :func:`torch.save` atomically: a crash leaves the
    old file or none, and at worst a ``.tmp`` file (see :func:`remove_temporaries`)."""
    data = plain(obj)
    _atomic_write(Path(path), lambda f: torch.save(data, f))


def save_json(obj: Any, path: str | Path) -> None:
    """Write ``obj`` as indented JSON atomically."""
    _atomic_write(Path(path), lambda f: f.write((json.dumps(obj, indent=2, default=str) + "\n").encode()))


def load(path: str | Path, *, what: str = "checkpoint") -> Any:
    """Load a file written by :func:`save`, with ``torch.load(weights_only=True)``.

    Raises:
        CheckpointError: The file is missing, cannot be read (corrupt or truncated), or needs
            more than plain data to load (unsafe: it is refused before anything of it runs).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{what} not found: {path}")
    try:
        return current_names(torch.load(path, map_location="cpu", weights_only=True))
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
    """``saved`` (a stage result, a training state or the options a run saved) with the field
    names of older versions translated (:data:`RENAMED_FIELDS`), in its saved options (``"args"``)
    too. The one place that knows the old names; anything but a dict is returned as it is.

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
        if t.is_floating_point() and t.dim() >= 1 and t.shape[0] == population:
            bad |= ~torch.isfinite(t.reshape(population, -1)).all(dim=1).cpu()
    return bad.numpy()
