"""The paper's own quantities over a run: V of (17) in parts, theta, |a_tilde|, Theorem 2's errors.

Computed from a run's arrays (``Recorder.finish`` for ``adacov sim`` and the demo, ``adacov
plot`` for recorded runs), with the true density of the scenario; see docs/algorithm.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from adacov.runtime.coverage import lyapunov

Array = npt.NDArray[Any]


@dataclass
class PaperQuantities:
    """Per sample (T,) or per sample and robot (T, n); NaN where not known."""

    V: Array  # (T,) V of (17) = V_H + sum_i (V_est + V_steer), NaN where H was not computed
    V_H: Array  # (T,) H / 2 under the true density
    V_est: Array  # (T, n) 1/2 a_tilde_i^T Gamma^-1 a_tilde_i
    V_steer: Array  # (T, n) 1/2 (alpha_i^2 + h theta_i^2)
    a_err: Array  # (T, n) |a_tilde_i|
    pred_visited: Array  # (T, n) relative RMS of K(p(tau))^T a_tilde_i since the switch


def paper_quantities(
    t: Array,
    positions: Array,
    a_hat: Array,
    alpha: Array,
    theta: Array,
    H: Array,
    *,
    a_at: Callable[[float], Array],
    switch_times: Sequence[float],
    basis: Any,
    Gamma: Array,
    h: float,
) -> PaperQuantities:
    """Walk the run once: the visited-point sums restart at every switching time."""
    T, n = alpha.shape
    V_est, a_err, pred = (np.full((T, n), np.nan) for _ in range(3))
    visited = lyapunov.VisitedError(n, basis.m)
    switches = sorted(float(s) for s in switch_times)
    nxt = 0
    for k in range(T):
        while nxt < len(switches) and switches[nxt] <= float(t[k]) + 1e-9:
            visited.reset()
            nxt += 1
        a = np.asarray(a_at(float(t[k])), dtype=np.float64)
        ok = np.isfinite(positions[k]).all(axis=1) & np.isfinite(a_hat[k]).all(axis=1)
        if not ok.any():
            continue
        A = np.where(ok[:, None], a_hat[k], a).astype(np.float64)
        P = np.where(ok[:, None], positions[k], 0.0)
        K = basis.K_many(P)
        visited.add(K, K @ a, ok)
        V_est[k, ok] = lyapunov.estimation_part(A, a, Gamma)[ok]
        a_err[k, ok] = lyapunov.parameter_error(A, a)[ok]
        pred[k, ok] = visited.value(A, a)[ok]
    V_steer = lyapunov.steering_part(alpha, theta, h)
    V_H = 0.5 * np.asarray(H, dtype=np.float64)
    V = V_H + np.nansum(V_est, axis=1) + np.nansum(V_steer, axis=1)
    return PaperQuantities(V, V_H, V_est, V_steer, a_err, pred)


def trace_quantities(trace: Any, Gamma: Array, h: float) -> PaperQuantities | None:
    """paper_quantities of a RunTrace (a recorded run); None without a known true density."""
    from adacov.runtime.coverage.basis import GaussianBasis

    if not trace.true_a:
        return None
    return paper_quantities(
        trace.t,
        trace.positions,
        trace.a_hat,
        trace.alpha,
        trace.theta,
        trace.H,
        a_at=trace.true_a_at,
        switch_times=trace.switch_times,
        basis=GaussianBasis(np.asarray(trace.means, dtype=float), trace.sigma2),
        Gamma=Gamma,
        h=h,
    )


def max_rise_within_intervals(
    t: Array, values: Array, switch_times: Sequence[float]
) -> float | None:
    """The largest rise of ``values`` between consecutive finite samples of one switching
    interval, relative to the interval's first value (None without two such samples)."""
    edges = [*sorted(float(s) for s in switch_times), math.inf]
    worst: float | None = None
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = (t >= lo - 1e-9) & (t < hi - 1e-9) & np.isfinite(values)
        v = values[sel]
        if len(v) < 2 or not v[0] > 0:
            continue
        rise = float(np.max(np.diff(v)) / v[0])
        worst = rise if worst is None else max(worst, rise)
    return worst


def floors(t: Array, series: dict[str, Array], switch_times: Sequence[float]) -> dict[str, Any]:
    """``<name>_floor``: the median of each series over the last quarter of the last switching
    interval, where a noisy run has settled to what the noise allows."""
    start = max([float(s) for s in switch_times if s <= float(t[-1])], default=float(t[0]))
    sel = t >= start + 0.75 * (float(t[-1]) - start)
    out: dict[str, Any] = {}
    for name, values in series.items():
        v = np.asarray(values, dtype=float)[sel]
        v = v[np.isfinite(v)]
        out[f"{name}_floor"] = float(np.median(v)) if v.size else None
    return out


def park_switches(parked: Array | None) -> list[int] | None:
    """Per robot: how often it went parked <-> moving (chattering shows here)."""
    if parked is None:
        return None
    p = np.asarray(parked, dtype=bool)
    return np.count_nonzero(p[1:] != p[:-1], axis=0).astype(int).tolist()


def summary_fields(
    q: PaperQuantities, t: Array, theta: Array, switch_times: Sequence[float]
) -> dict[str, Any]:
    """The final values and the V check of a run, for ``summary.json``."""
    last = -1
    finite_V = np.flatnonzero(np.isfinite(q.V))
    HE = q.V_H + np.nansum(q.V_est, axis=1)
    return {
        "V_final": float(q.V[finite_V[-1]]) if finite_V.size else None,
        "V_H_final": float(q.V_H[finite_V[-1]]) if finite_V.size else None,
        "V_est_final": float(np.nansum(q.V_est[last])),
        "V_steer_final": float(np.nansum(q.V_steer[last])),
        "theta_abs_max_final": float(np.nanmax(np.abs(theta[last]))),
        "a_err_final": float(np.nanmean(q.a_err[last])),
        "prediction_error_visited_final": float(np.nanmean(q.pred_visited[last])),
        "V_HE_max_rise_rel": max_rise_within_intervals(t, HE, switch_times),
        "V_max_rise_rel": max_rise_within_intervals(t, q.V, switch_times),
    }
