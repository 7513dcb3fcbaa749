"""Plots of a recorded run beyond tools/plots.py: the paper's Fig. 4, H(t) and a robot's estimate.

Fig. 4 of the paper shows ρ̄ (26) and c_a (27) of the lab run with a filtered curve in red on top
of the noisy signal; here it is a zero-phase Butterworth low-pass (``scipy.signal.filtfilt``), so
the filtered curve does not lag the switching times. Each ``*_figure`` returns the Figure (for
tests) and each ``plot_*`` saves it as a PNG.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from adacov.tools.plots.figures import _positive, _pyplot, _save, _switches
from adacov.tools.sim.trace import RunTrace

Array = npt.NDArray[Any]


def lowpass(values: Array, fs_hz: float, cutoff_hz: float = 0.2, order: int = 2) -> Array:
    """Zero-phase low-pass of a series with gaps: NaNs bridged for the filter, then put back."""
    from scipy.signal import butter, filtfilt

    y = np.asarray(values, dtype=float)
    ok = np.isfinite(y)
    out = np.full_like(y, np.nan)
    if ok.sum() < 2:
        return out
    idx = np.arange(len(y))
    filled = np.interp(idx, idx[ok], y[ok])
    wn = min(cutoff_hz / (0.5 * fs_hz), 0.99)
    b, a = butter(order, wn)
    if len(filled) > 3 * max(len(a), len(b)):
        out[ok] = filtfilt(
            b, a, filled, padtype="even", padlen=min(len(filled) - 1, int(fs_hz / cutoff_hz))
        )[ok]
    else:  # too short to pad for filtfilt: a centred moving average instead
        k = max(1, min(len(filled), int(round(fs_hz / cutoff_hz / 4))))
        out[ok] = np.convolve(filled, np.ones(k) / k, mode="same")[ok]
    return out


def lowpass_between_switches(trace: RunTrace, values: Array, cutoff_hz: float) -> Array:
    """``lowpass`` of each stretch between switching times: the jump at t_s is not smeared."""
    fs = _sample_rate(trace)
    edges = np.searchsorted(trace.t, [s for s in trace.switch_times if s > trace.t[0]])
    out = np.full(len(values), np.nan)
    for lo, hi in zip([0, *edges], [*edges, len(values)], strict=True):
        if hi > lo:
            out[lo:hi] = lowpass(np.asarray(values[lo:hi]), fs, cutoff_hz)
    return out


def _sample_rate(trace: RunTrace) -> float:
    dt = np.diff(trace.t)
    return 1.0 / float(np.median(dt)) if len(dt) else 10.0


def fig4_figure(trace: RunTrace, cutoff_hz: float = 0.2) -> Any:
    """Fig. 4: (a) ρ̄(t) (26) and (b) c_a(t) (27), raw and low-pass filtered (red) between
    switching times."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    series = (
        (trace.rho_bar, r"$\bar\rho$ [m]", r"(a) mean distance to the centroid $\bar\rho(t)$ (26)"),
        (trace.c_a, r"$c_a$ [density$^2$]", r"(b) consensus error $c_a(t)$ (27)"),
    )
    for ax, (y, ylabel, title) in zip(axes, series, strict=True):
        ax.plot(trace.t, y, color="tab:blue", lw=0.7, alpha=0.6, label="measured")
        ax.plot(
            trace.t,
            lowpass_between_switches(trace, y, cutoff_hz),
            color="red",
            lw=1.8,
            label=f"filtered (zero-phase Butterworth, {cutoff_hz:g} Hz)",
        )
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.set_ylim(bottom=0.0)
        _switches(ax, trace)
        ax.set_xlim(trace.t[0], trace.t[-1])  # a switching time after the run is not drawn
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    name = trace.meta.get("scenario", "run")
    fig.suptitle(f"{name}: {trace.n} robots (cf. the paper's Fig. 4)")
    fig.tight_layout()
    return fig


def plot_fig4(trace: RunTrace, path: str | Path, cutoff_hz: float = 0.2) -> Path:
    return _save(fig4_figure(trace, cutoff_hz), _pyplot(), path)


def cost_figure(trace: RunTrace, against: str) -> Any:
    """H(t) of (1), labelled with the density it was computed against ("true" or "estimated")."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 4))
    ok = np.isfinite(trace.H)
    ax.semilogy(trace.t[ok], _positive(trace.H[ok]), marker=".", ms=3, label="H(t), fleet")
    _switches(ax, trace)
    ax.set_xlim(trace.t[0], trace.t[-1])
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"H [density $\cdot$ m$^4$]")
    phi = r"\phi" if against == "true" else r"\hat\phi = K^T \bar{\hat a}"
    ax.set_title(
        rf"coverage cost $H = \sum_i \int_{{V_i}} |q-p_i|^2 {phi}\,dq$ (1), {against} density"
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_cost_estimated(trace: RunTrace, path: str | Path) -> Path:
    return _save(cost_figure(trace, "estimated"), _pyplot(), path)


def estimate_figure(trace: RunTrace, robot: str | None = None) -> Any:
    """One robot's final density estimate K^T â_i beside the truth (when known), with the final
    Voronoi cells and every trajectory on both."""
    from adacov.runtime.coverage.basis import GaussianBasis
    from adacov.runtime.coverage.geometry import Region, voronoi_partition

    plt = _pyplot()
    j = trace.robot_ids.index(robot) if robot is not None else 0
    region = Region(np.asarray(trace.region, dtype=float))
    basis = GaussianBasis(trace.means, trace.sigma2)
    a_i = _last_finite(trace.a_hat[:, j, :])
    truth = trace.true_a_at(float(trace.t[-1]))
    panels = [(a_i, rf"estimate $\hat\phi_i$ of {trace.robot_ids[j]}")]
    if truth is not None:
        panels.append((np.asarray(truth), r"true density $\phi$"))
    xmin, ymin, xmax, ymax = region.bounds
    gx, gy = np.meshgrid(np.linspace(xmin, xmax, 140), np.linspace(ymin, ymax, 140))
    fields = [(basis.K_xy(gx.ravel(), gy.ravel()) @ a).reshape(gx.shape) for a, _ in panels]
    vmax = max(float(np.nanmax(f)) for f in fields)
    width = 6.0 * len(panels)
    fig, axes = plt.subplots(1, len(panels), figsize=(width, 6 * (ymax - ymin) / (xmax - xmin) + 1))
    axes = np.atleast_1d(axes)
    final = np.array([_last_finite(trace.positions[:, k, :]) for k in range(trace.n)])
    cells = voronoi_partition(region, final) if np.isfinite(final).all() else []
    for ax, field, (_, title) in zip(axes, fields, panels, strict=True):
        mesh = ax.pcolormesh(gx, gy, field, shading="auto", cmap="viridis", vmin=0, vmax=vmax)
        for cell in cells:
            closed = np.vstack([cell, cell[:1]])
            ax.plot(closed[:, 0], closed[:, 1], color="white", lw=1.0)
        for k in range(trace.n):
            ax.plot(trace.positions[:, k, 0], trace.positions[:, k, 1], color="orange", lw=0.6)
        ax.plot(final[:, 0], final[:, 1], "o", color="red", ms=5)
        ax.plot(final[j, 0], final[j, 1], "*", color="yellow", ms=12, label=trace.robot_ids[j])
        ax.set_xlim(xmin, xmax)
        ax.set_ylim(ymin, ymax)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"{title} at t = {trace.t[-1]:.0f} s")
        ax.legend(loc="upper left", fontsize=8)
        fig.colorbar(mesh, ax=ax, label="density", fraction=0.046, pad=0.04)
    fig.tight_layout()
    return fig


def plot_estimate(trace: RunTrace, path: str | Path, robot: str | None = None) -> Path:
    return _save(estimate_figure(trace, robot), _pyplot(), path)


def _last_finite(rows: Array) -> Array:
    """The last row without NaN (a robot's final state), or NaNs if it never reported."""
    ok = np.all(np.isfinite(rows), axis=1)
    return np.asarray(rows[np.nonzero(ok)[0][-1]] if ok.any() else rows[-1], dtype=float)
