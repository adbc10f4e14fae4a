"""Up-front checks of the learners' option values, with messages that name the command-line option."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from agile_newton.errors import OptionError

Rule = tuple[str, Callable[[Any], bool]]
"""What a value must be (for the message) and the test it must pass."""


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _integer(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


POSITIVE_INT: Rule = ("a positive integer", lambda v: _integer(v) and v >= 1)
POSITIVE: Rule = ("a positive finite number", lambda v: _number(v) and v > 0)
POSITIVE_EACH: Rule = (
    "a positive finite number, or a list of them",
    lambda v: bool(v) and all(_number(x) and x > 0 for x in v)
    if isinstance(v, (tuple, list))
    else _number(v) and v > 0,
)
NON_NEGATIVE: Rule = ("a finite number >= 0", lambda v: _number(v) and v >= 0)
UNIT: Rule = ("in [0, 1]", lambda v: _number(v) and 0 <= v <= 1)
WIDTHS: Rule = (
    "a list of positive layer widths",
    lambda v: all(_integer(w) and w >= 1 for w in v),
)


def flag(prefix: str, name: str) -> str:
    """The command-line spelling of field ``name`` under ``prefix`` (``"--ppo."`` + ``num_mini_batches``)."""
    return f"{prefix}{name.replace('_', '-')}"


def check_fields(config: Any, rules: Mapping[str, Rule], prefix: str) -> None:
    """Raise :class:`~agile_newton.errors.OptionError` for the first field of ``config`` breaking its rule."""
    for name, (what, ok) in rules.items():
        value = getattr(config, name)
        if not ok(value):
            raise OptionError(f"{flag(prefix, name)} must be {what}, got {value!r}")
