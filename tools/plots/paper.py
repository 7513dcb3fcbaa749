"""The paper's own quantities of a run as one figure: V of (17) in parts, theta_i, |a_tilde_i| and
Theorem 2's prediction error over the visited points against the one at the current positions."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from adacov.tools.plots.figures import _positive, _pyplot, _save, _switches
from adacov.tools.sim.trace import RunTrace


def _panel_V(ax: Any, trace: RunTrace) -> None:
    t = trace.t
    assert trace.V_H is not None and trace.V_est is not None and trace.V_steer is not None
    ok = np.isfinite(trace.V_H)
    if trace.V is not None and ok.any():
        ax.semilogy(t[ok], _positive(trace.V[ok]), color="black", label="V (17)")
        ax.semilogy(t[ok], _positive(trace.V_H[ok]), label="H / 2")
    ax.semilogy(
        t,
        _positive(np.nansum(trace.V_est, axis=1)),
        label=r"$\sum \frac{1}{2}\tilde a^T\Gamma^{-1}\tilde a$",
    )
    ax.semilogy(
        t,
        _positive(np.nansum(trace.V_steer, axis=1)),
        label=r"$\sum \frac{1}{2}(\alpha^2 + h\theta^2)$",
    )
    ax.set_title("(a) Lyapunov-like function V of (17) and its parts")


def unwrapped(theta: np.ndarray) -> np.ndarray:
    """(T, n) theta with each robot's 2 pi steps between finite samples removed (np.unwrap per
    column over its finite samples; NaN stays NaN). For the plot only: a robot that starts again
    from rest takes theta in (-pi, pi] afresh (docs/algorithm.md), which would read as a jump."""
    out = np.array(theta, dtype=np.float64, copy=True)
    for col in out.T:
        ok = np.isfinite(col)
        col[ok] = np.unwrap(col[ok])
    return out


def _panel_theta(ax: Any, trace: RunTrace) -> None:
    ax.plot(trace.t, unwrapped(trace.theta), lw=0.4, alpha=0.5, color="tab:blue")
    ax.plot(
        trace.t,
        np.nanmean(np.abs(trace.theta), axis=1),
        color="tab:red",
        label=r"mean $|\theta_i|$",
    )
    ax.set_ylabel(r"$\theta_i$ [rad], unwrapped")
    ax.set_title(
        r"(b) $\theta_i$ (Theorem 2: $\to 0$ while moving; a parked robot keeps its own), drawn"
        "\n"
        r"unwrapped: the $2\pi$ steps of restarts from rest are removed, so a line may wind past"
        r" $\pm\pi$; the data keep $\theta$ as computed",
        fontsize=9,
    )


def _panel_a_err(ax: Any, trace: RunTrace) -> None:
    assert trace.a_err is not None
    ax.semilogy(trace.t, _positive(np.nanmean(trace.a_err, axis=1)), label="mean")
    ax.semilogy(trace.t, _positive(np.nanmax(trace.a_err, axis=1)), lw=0.7, label="worst robot")
    ax.set_ylabel(r"$\|\tilde a_i\|$")
    ax.set_title(r"(c) parameter error $\|\hat a_i - a\|$ (need not vanish)")


def _panel_pred(ax: Any, trace: RunTrace) -> None:
    assert trace.pred_visited is not None
    ax.semilogy(trace.t, _positive(np.nanmean(trace.pred_visited, axis=1)),
                label=r"over visited points since $t_s$ (RMS)")  # fmt: skip
    ax.semilogy(trace.t, _positive(np.nanmean(trace.pred_error, axis=1)), lw=0.8,
                label="at the current positions")  # fmt: skip
    ax.set_ylabel("relative error")
    ax.set_xlabel("time [s]")
    ax.set_title(r"(d) Theorem 2: $|K(p_i(\tau))^T\tilde a_i| / \phi$, mean over robots")


def plot_lyapunov(trace: RunTrace, path: str | Path) -> Path | None:
    """The figure, or None when the trace has no paper quantities (no true density known)."""
    if trace.V_est is None or trace.a_err is None or not np.isfinite(trace.V_est).any():
        return None
    plt = _pyplot()
    fig, axes = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    for panel, ax in zip((_panel_V, _panel_theta, _panel_a_err, _panel_pred), axes, strict=True):
        panel(ax, trace)
        _switches(ax, trace)
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(f"{trace.meta.get('scenario', 'run')}: {trace.n} robots, the paper's quantities")
    fig.tight_layout()
    return _save(fig, plt, path)
