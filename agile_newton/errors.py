"""Errors in what was asked for (options, files, runs), as opposed to bugs.

The command-line tools report a :class:`UserError` as one ``error:`` line and exit status 2;
anything else keeps its traceback.
"""

from __future__ import annotations

__all__ = ["CheckpointError", "OptionError", "UserError"]


class UserError(Exception):
    """A problem with the options or files given, or with the run they describe."""


class OptionError(UserError, ValueError):
    """An option (or a combination of options) that cannot work; the message names the option."""


class CheckpointError(UserError, ValueError):
    """A checkpoint, stage result or program file is missing, unreadable, unsafe or unusable."""
