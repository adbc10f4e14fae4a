"""Errors the command-line tools report as one ``error:`` line and exit status 2.

Only these are reported that way: anything else (a bug, an unexpected library error) keeps its
traceback.
"""

from __future__ import annotations


class UserError(Exception):
    """A problem with the options or files given, or with the run they describe."""


class OptionError(UserError, ValueError):
    """An option (or a combination of options) that cannot work."""


class CheckpointError(UserError, ValueError):
    """A checkpoint or stage result is missing, unreadable, unsafe or unusable."""


class OutputError(UserError, OSError):
    """An output file or directory cannot be written."""


class TrainingError(UserError, RuntimeError):
    """Training cannot go on (its loss or parameters became non-finite)."""
