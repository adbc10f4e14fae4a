"""The hurdle-height searches' generations: each generation's best program, success over its starts.

``PYTHONPATH=. python results/hurdle_height/plot.py`` writes ``results/hurdle_height/generations.png``.
"""

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HERE = Path(__file__).parent
STEPS = ("0.05", "0.1", "0.15", "0.2")


def _rows(run: str) -> list[dict]:
    with (HERE / run / "generations.csv").open() as f:
        return list(csv.DictReader(f))


def main() -> None:
    """Plot the steps, one after the other, against the control at 0.2 m."""
    fig, ax = plt.subplots(figsize=(8, 3.5))
    offset = 0
    for i, height in enumerate(STEPS):
        rows = _rows(f"steps_{height}")
        gens = [offset + int(r["generation"]) for r in rows]
        ax.plot(
            gens,
            [float(r["best_success"]) for r in rows],
            "o-",
            color="C0",
            label="steps" if i == 0 else None,
        )
        ax.axvline(offset - 0.5, color="0.8", lw=0.8)
        ax.text(offset, 1.02, f"{height} m", fontsize=8, color="C0")
        offset += len(rows)
    rows = _rows("control")
    ax.plot(
        [int(r["generation"]) for r in rows],
        [float(r["best_success"]) for r in rows],
        "s-",
        color="C3",
        label="control (0.2 m throughout)",
    )
    ax.set(xlabel="generation", ylabel="best program's success (16 starts)", ylim=(0, 1.08))
    ax.legend(loc="center right", fontsize=8)
    fig.tight_layout()
    fig.savefig(HERE / "generations.png", dpi=120)


if __name__ == "__main__":
    main()
