"""The command line shared by the benchmarks that print one JSON object."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import tyro
import warp as wp

ArgsT = TypeVar("ArgsT")


def run_json_benchmark(
    args_type: type[ArgsT], run: Callable[[ArgsT], dict[str, Any]], *, doc: str, argv: list[str] | None
) -> None:
    """Parse ``args_type`` from ``argv``, ``run`` it and print the result as JSON.

    The description is the first paragraph of ``doc``. A ``ValueError`` of ``run`` is bad input:
    one ``error:`` line and exit 2. Where the options have a ``json`` path, the result is also
    written there (MuJoCo Warp prints its solver warnings to stdout).
    """
    wp.config.log_level = wp.LOG_WARNING
    args = tyro.cli(args_type, args=argv, description=doc.split("\n\n")[0])
    try:
        result = run(args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from exc
    text = json.dumps(result, indent=2)
    print(text)
    path: Path | None = getattr(args, "json", None)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text + "\n")
