"""PNG plots of a RunTrace: the paper's Fig. 3 panels, the coverage cost H(t) and a map.

Switching times are dashed green vertical lines, as in the paper. Matplotlib runs headless (Agg).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from adacov.tools.sim.trace import RunTrace

Array = npt.NDArray[Any]


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _switches(ax: Any, trace: RunTrace) -> None:
    """Dashed green lines at the switching times within the run (later ones stretch the axis)."""
    end = float(trace.t[-1]) if len(trace.t) else 0.0
    for i, ts in enumerate(t for t in trace.switch_times if t <= end):
        label = "switching time $t_s$" if i == 0 else None
        ax.axvline(ts, color="green", linestyle="--", linewidth=1.0, label=label)


def _positive(values: Array) -> Array:
    """Values for a log axis: non-positive and NaN entries hidden."""
    out = np.asarray(values, dtype=float).copy()
    out[~(out > 0)] = np.nan
    return out


def _parking_radius(ax: Any, trace: RunTrace) -> None:
    """The robots' mean parking radius over time (it follows their cells), else the config's
    fixed rho_min: with a cell-relative radius the config's value is only the floor."""
    series = trace.rho_min
    if series is not None and np.isfinite(series).any():
        ax.semilogy(trace.t, _positive(np.nanmean(series, axis=1)), color="grey", lw=0.8, ls=":",
                    label=r"mean $\rho_{min,i}$ (parking radius)")  # fmt: skip
    elif trace.meta.get("rho_min"):
        ax.axhline(trace.meta["rho_min"], color="grey", lw=0.8, ls=":", label=r"$\rho_{min}$")


def plot_fig3(trace: RunTrace, path: str | Path) -> Path:
    """Fig. 3: (a) prediction error, (b) rho_bar (26), (c) alpha_i, (d) consensus error c_a (27)."""
    plt = _pyplot()
    fig, axes = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    t = trace.t
    ax = axes[0]
    if np.isfinite(trace.pred_error).any():
        ax.semilogy(t, _positive(np.nanmean(trace.pred_error, axis=1)), label="mean over robots")
        ax.semilogy(t, _positive(np.nanmax(trace.pred_error, axis=1)), lw=0.7, label="worst robot")
    ax.set_ylabel(r"$|K(p_i)^T\tilde a_i| / \phi(p_i)$")
    ax.set_title("(a) prediction error at the robots (relative)")
    ax = axes[1]
    ax.semilogy(t, _positive(trace.rho_bar), label=r"$\bar\rho$")
    _parking_radius(ax, trace)
    ax.set_ylabel(r"$\bar\rho$ [m]")
    ax.set_title(r"(b) mean distance to the centroid $\bar\rho$ (26)")
    ax = axes[2]
    ax.plot(t, trace.alpha, lw=0.4, alpha=0.5, color="tab:blue")
    ax.plot(t, np.nanmean(np.abs(trace.alpha), axis=1), color="tab:red", label=r"mean $|\alpha_i|$")
    ax.set_ylabel(r"$\alpha_i$ [rad]")
    ax.set_ylim(-np.pi * 1.05, np.pi * 1.05)
    ax.set_title(r"(c) heading error $\alpha_i$ of every robot")
    ax = axes[3]
    ax.semilogy(t, _positive(trace.c_a), label="$c_a$")
    ax.set_ylabel("$c_a$")
    ax.set_xlabel("time [s]")
    ax.set_title("(d) consensus error $c_a$ (27)")
    if not np.isfinite(trace.pred_error).any():
        axes[0].text(0.5, 0.5, "no true density known", transform=axes[0].transAxes, ha="center")
    for ax in axes:
        _switches(ax, trace)
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", fontsize=8)
    name = trace.meta.get("scenario", "run")
    fig.suptitle(f"{name}: {trace.n} robots (cf. the paper's Fig. 3)")
    fig.tight_layout()
    return _save(fig, plt, path)


def plot_cost(trace: RunTrace, path: str | Path) -> Path:
    """Coverage cost H(t) of (1) with the true density (samples where it was computed)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 4))
    ok = np.isfinite(trace.H)
    ax.plot(trace.t[ok], trace.H[ok], marker=".", ms=2, label="H(t), fleet")
    h_lloyd = trace.meta.get("H_lloyd")
    if h_lloyd:
        ax.axhline(h_lloyd, color="black", ls=":", lw=1, label="Lloyd optimum from final positions")
    h_best = trace.meta.get("H_best")
    if h_best and h_best < (h_lloyd or float("inf")) * (1 - 1e-9):
        ax.axhline(h_best, color="tab:red", ls="--", lw=1, label="best of a multi-start Lloyd")
    _switches(ax, trace)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"H [density $\cdot$ m$^4$]")
    ax.set_title(r"coverage cost $H = \sum_i \int_{V_i} |q - p_i|^2 \phi(q)\,dq$ (1), true $\phi$")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, plt, path)


def plot_map(trace: RunTrace, path: str | Path, truth_a: Array | None = None) -> Path:
    """True density heat map, final Voronoi cells, trajectories, final positions and centroids."""
    from adacov.runtime.coverage.basis import GaussianBasis
    from adacov.runtime.coverage.geometry import Region, voronoi_partition

    plt = _pyplot()
    region = Region(np.asarray(trace.region, dtype=float))
    basis = GaussianBasis(trace.means, trace.sigma2)
    a = truth_a if truth_a is not None else trace.true_a_at(float(trace.t[-1]))
    xmin, ymin, xmax, ymax = region.bounds
    fig, ax = plt.subplots(figsize=(7, 7 * (ymax - ymin) / (xmax - xmin) + 0.6))
    if a is not None:
        gx, gy = np.meshgrid(np.linspace(xmin, xmax, 160), np.linspace(ymin, ymax, 160))
        phi = (basis.K_xy(gx.ravel(), gy.ravel()) @ np.asarray(a)).reshape(gx.shape)
        mesh = ax.pcolormesh(gx, gy, phi, shading="auto", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label=r"true density $\phi(q)$", fraction=0.046, pad=0.04)
    final = trace.positions[-1]
    ok = np.all(np.isfinite(final), axis=1)
    for cell in voronoi_partition(region, final[ok]):
        closed = np.vstack([cell, cell[:1]])
        ax.plot(closed[:, 0], closed[:, 1], color="white", lw=1.0)
    for j in range(trace.n):
        ax.plot(trace.positions[:, j, 0], trace.positions[:, j, 1], color="orange", lw=0.6)
    ax.plot(
        trace.positions[0, :, 0],
        trace.positions[0, :, 1],
        "o",
        mfc="none",
        mec="orange",
        ms=5,
        label="start",
    )
    ax.plot(final[:, 0], final[:, 1], "o", color="red", ms=5, label="final position")
    if trace.centroids is not None:
        c = trace.centroids[-1]
        ax.plot(c[:, 0], c[:, 1], "x", color="cyan", ms=6, label="estimated centroid")
    border = np.vstack([region.vertices, region.vertices[:1]])
    ax.plot(border[:, 0], border[:, 1], color="black", lw=1.5)
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    name = trace.meta.get("scenario", "run")
    ax.set_title(f"{name}: trajectories and final Voronoi cells at t = {trace.t[-1]:.0f} s")
    # below the axes, so that it never hides a trajectory
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3, fontsize=8, frameon=False)
    fig.tight_layout()
    return _save(fig, plt, path)


def _save(fig: Any, plt: Any, path: str | Path) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
