"""A sweep's summary plot: each metric against one swept parameter, median and spread over seeds,
one line per combination of the other swept parameters."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

#: the metrics plotted (log axis for all: ratios near 1 are shown as ratio - 1)
PLOTTED = (
    ("H_best_ratio", "H / H_best - 1"),
    ("c_a_final", "c_a final"),
    ("prediction_error_visited_final", "prediction error, visited"),
    ("rho_bar_final", "rho_bar final [m]"),
)


def _groups(rows: list[dict[str, Any]], key: str, others: list[str]) -> dict[tuple, dict]:
    """(other values) -> {value of key: [rows]}."""
    out: dict[tuple, dict[Any, list[dict[str, Any]]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        out[tuple(r[o] for o in others)][r[key]].append(r)
    return out


def _series(cells: dict[Any, list[dict[str, Any]]], metric: str) -> tuple[list, list, list, list]:
    xs, med, lo, hi = [], [], [], []
    for x in sorted(cells, key=lambda v: (isinstance(v, str), v)):
        vals = np.array([r[metric] for r in cells[x]], dtype=float)
        if metric == "H_best_ratio":
            vals = vals - 1.0
        vals = vals[np.isfinite(vals)]
        if not vals.size:
            continue
        xs.append(x)
        med.append(float(np.median(vals)))
        lo.append(float(vals.min()))
        hi.append(float(vals.max()))
    return xs, med, lo, hi


def plot_sweep(rows: list[dict[str, Any]], key: str, keys: list[str], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    others = [k for k in keys if k != key]
    fig, axes = plt.subplots(len(PLOTTED), 1, figsize=(7, 2.6 * len(PLOTTED)), sharex=True)
    numeric = all(isinstance(r[key], int | float) for r in rows)
    for ax, (metric, label) in zip(axes, PLOTTED, strict=True):
        for other, cells in _groups(rows, key, others).items():
            xs, med, lo, hi = _series(cells, metric)
            if not xs:
                continue
            pos = xs if numeric else list(range(len(xs)))
            name = ", ".join(f"{o.split('.')[-1]}={v}" for o, v in zip(others, other, strict=True))
            line = ax.plot(pos, med, marker="o", label=f"median {name}".strip())[0]
            ax.fill_between(pos, lo, hi, color=line.get_color(), alpha=0.2)
        ax.set_ylabel(label)
        if any(v > 0 for r in rows if math.isfinite(v := float(r[metric]))):
            ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    if numeric and all(r[key] > 0 for r in rows):
        axes[-1].set_xscale("log")
    axes[-1].set_xlabel(key)
    axes[0].legend(fontsize=8)
    seeds = len({r["seed"] for r in rows})
    fig.suptitle(f"sweep of {key}: median and min-max over {seeds} seeds")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
