"""The code a run ran: the git commit of this project's checkout, and how its tracked files differ.

That is whether the tracked files differ from that commit, and a hash of how they differ.

Every stage records it (:func:`code_revision`) in its ``config.json``, ``best.pt`` and ``last.pt``
under :data:`CODE_KEY`, as rsl_rl's logger records the commit and diff of a run. The diff is that
of ``git diff HEAD`` (staged and unstaged changes of tracked files; untracked files are not part of
it), hashed with SHA-256. Outside a git checkout, or without git, every value is ``None`` and the
run goes on.
"""

from __future__ import annotations

import hashlib
import os
import re
import subprocess
from pathlib import Path
from typing import Any

__all__ = ["CODE_KEY", "GIT_TIMEOUT_S", "PROJECT_ROOT", "code_revision", "describe", "unknown_revision"]

CODE_KEY = "code"
"""Key of the revision in a stage's ``config.json``, ``best.pt`` and ``last.pt``."""
PROJECT_ROOT = Path(__file__).resolve().parent.parent
"""The directory holding this project's packages: its checkout, when it runs from one."""
GIT_TIMEOUT_S = 5.0
"""Most time one ``git`` command may take [s]; a slower one leaves its value unknown."""
_DIFF_OPTIONS = (
    "--binary",  # binary changes by content; implies full blob ids
    "--no-color",
    "--no-ext-diff",
    "--no-textconv",
    "--src-prefix=a/",
    "--dst-prefix=b/",
)
"""Options of ``git diff HEAD`` that keep its text, and so its hash, independent of git settings."""


def unknown_revision() -> dict[str, Any]:
    """The revision of code that is not in a git checkout: every value ``None``."""
    return {"commit": None, "dirty": None, "diff_sha256": None}


def _git(directory: Path, *args: str, timeout_s: float) -> bytes | None:
    """The output of ``git -C directory <args>``, or ``None`` if it fails, times out or git is absent."""
    # the checkout of ``directory``, whatever repository the caller's GIT_* variables point at;
    # no optional locks: reading the state must not block a commit made at the same time
    env = {key: value for key, value in os.environ.items() if not key.startswith("GIT_")}
    env["GIT_OPTIONAL_LOCKS"] = "0"
    try:
        done = subprocess.run(
            ["git", "-C", str(directory), *args],
            stdin=subprocess.DEVNULL,
            capture_output=True,
            timeout=timeout_s,
            env=env,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout if done.returncode == 0 else None


def code_revision(root: str | Path = PROJECT_ROOT, *, timeout_s: float = GIT_TIMEOUT_S) -> dict[str, Any]:
    """The git revision of the code in ``root``.

    Args:
        root: A directory of the code: by default the one holding this project's packages. It
            counts as a checkout only if git tracks files in it, so packages installed into a
            directory that some other repository merely contains give no revision.
        timeout_s: Most time each ``git`` command may take [s].

    Returns:
        ``commit`` (the hex id of ``HEAD``), ``dirty`` (whether tracked files, staged or not,
        differ from it) and ``diff_sha256`` (SHA-256 hex of the ``git diff HEAD`` text; ``None``
        for a clean tree). Each is ``None`` where it cannot be told: ``root`` is not in a git
        checkout, git is missing or too slow, or the repository has no commit yet.
    """
    revision = unknown_revision()
    root = Path(root)
    if not root.is_dir():
        return revision
    top = _git(root, "rev-parse", "--show-toplevel", timeout_s=timeout_s)
    tracked = _git(root, "ls-files", "-z", "--", ".", timeout_s=timeout_s)
    if not top or not tracked:
        return revision
    top_dir = Path(os.fsdecode(top.rstrip(b"\n")))
    head = _git(top_dir, "rev-parse", "--verify", "--quiet", "HEAD^{commit}", timeout_s=timeout_s)
    commit = head.decode(errors="replace").strip() if head else ""
    if not re.fullmatch(r"[0-9a-f]{40}|[0-9a-f]{64}", commit):
        return revision
    revision["commit"] = commit
    diff = _git(top_dir, "diff", "HEAD", *_DIFF_OPTIONS, timeout_s=timeout_s)
    if diff is not None:
        revision["dirty"] = bool(diff)
        revision["diff_sha256"] = hashlib.sha256(diff).hexdigest() if diff else None
    return revision


def describe(saved: Any) -> str:
    """One line on the code a result records under :data:`CODE_KEY` (``saved``: its value).

    Returns:
        ``"<commit>"``, ``"<commit> with uncommitted changes (diff sha256 <first 12 hex>)"``,
        ``"<commit>, clean state unknown"``, ``"unknown (not in a git checkout)"`` for a run of
        code outside one, or ``"unknown (not recorded)"`` for a result of a version that did not
        record it.
    """
    if not isinstance(saved, dict):
        return "unknown (not recorded)"
    if not isinstance(saved.get("commit"), str):
        return "unknown (not in a git checkout)"
    commit, dirty, digest = saved["commit"], saved.get("dirty"), saved.get("diff_sha256")
    if dirty is True:
        detail = f" (diff sha256 {digest[:12]})" if isinstance(digest, str) else ""
        return f"{commit} with uncommitted changes{detail}"
    if dirty is False:
        return commit
    return f"{commit}, clean state unknown"
