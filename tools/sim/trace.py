"""A run's per-tick record (``RunTrace``): what the simulator writes and every plot reads.

Saved as ``DIR/trace.npz`` (arrays) plus ``DIR/trace_meta.json`` (names, switching times, the
scenario). ``H`` may be NaN on ticks where it was not computed (the simulator computes it every
few ticks because it is a full Voronoi partition); plots skip NaN.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from adacov.runtime.messages import StateMsg

Array = npt.NDArray[Any]
#: the arrays with one entry per sample (axis 0 is time)
PER_SAMPLE = (
    "t",
    "positions",
    "headings",
    "rho",
    "alpha",
    "theta",
    "pred_error",
    "a_hat",
    "c_a",
    "H",
    "rho_bar",
    "centroids",
)
_ARRAYS = (*PER_SAMPLE, "region", "means")


@dataclass
class RunTrace:
    """Time series of a fleet: T samples of n robots with m parameters each."""

    t: Array  # (T,) seconds
    positions: Array  # (T, n, 2) metres
    headings: Array  # (T, n) rad
    rho: Array  # (T, n) metres, distance to the centroid
    alpha: Array  # (T, n) rad
    theta: Array  # (T, n) rad
    pred_error: Array  # (T, n) |K(p_i)^T (a_i - a)| / phi(p_i), NaN without a known truth
    a_hat: Array  # (T, n, m) float32
    c_a: Array  # (T,) consensus error (27)
    H: Array  # (T,) coverage cost (1) with the true density, NaN where not computed
    rho_bar: Array  # (T,) mean rho (26)
    switch_times: list[float]
    region: Array  # (k, 2) region vertices, CCW
    means: Array  # (m, 2) basis means
    sigma2: float
    true_a: list[Array] | None  # the true parameters from each switching time on
    robot_ids: list[str]
    centroids: Array | None = None  # (T, n, 2) each robot's estimated centroid
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.positions.shape[1])

    def true_a_at(self, t: float) -> Array | None:
        """The true parameter vector holding at time t (held from the last switch)."""
        if not self.true_a:
            return None
        idx = int(np.searchsorted(np.asarray(self.switch_times), t, side="right")) - 1
        return self.true_a[max(idx, 0)]

    def save(self, directory: str | Path) -> Path:
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        arrays = {k: getattr(self, k) for k in _ARRAYS if getattr(self, k) is not None}
        arrays["a_hat"] = np.asarray(self.a_hat, dtype=np.float32)
        if self.true_a:
            arrays["true_a"] = np.stack(self.true_a)
        np.savez_compressed(out / "trace.npz", **arrays)
        meta = {
            "switch_times": list(self.switch_times),
            "sigma2": self.sigma2,
            "robot_ids": list(self.robot_ids),
            "meta": self.meta,
        }
        (out / "trace_meta.json").write_text(json.dumps(meta, indent=2) + "\n")
        return out / "trace.npz"

    @classmethod
    def load(cls, directory: str | Path) -> RunTrace:
        src = Path(directory)
        meta = json.loads((src / "trace_meta.json").read_text())
        with np.load(src / "trace.npz") as data:
            arrays = {k: data[k] for k in data.files}
        true_a = list(arrays.pop("true_a")) if "true_a" in arrays else None
        return cls(
            **{k: arrays.get(k) for k in _ARRAYS},  # type: ignore[arg-type]
            switch_times=[float(t) for t in meta["switch_times"]],
            sigma2=float(meta["sigma2"]),
            true_a=true_a,
            robot_ids=list(meta["robot_ids"]),
            meta=dict(meta.get("meta", {})),
        )

    @classmethod
    def from_states(
        cls,
        states: Sequence[tuple[float, StateMsg]],
        *,
        region: Array,
        means: Array,
        sigma2: float,
        switch_times: Sequence[float] = (),
        true_a: Sequence[Array] | None = None,
        period_s: float = 0.1,
        meta: dict[str, Any] | None = None,
    ) -> RunTrace:
        """Resample received states (local receive time, message) onto a ``period_s`` grid.

        Each robot's newest state at or before a grid time is held (NaN before its first one).
        ``H`` is left NaN: it needs every robot's exact simultaneous pose.
        """
        if not states:
            raise ValueError("no states to build a trace from")
        from adacov.runtime.coverage import metrics
        from adacov.runtime.coverage.basis import GaussianBasis

        ordered = sorted(states, key=lambda s: s[0])
        ids = sorted({msg.robot for _, msg in ordered})
        col = {r: i for i, r in enumerate(ids)}
        m = len(ordered[0][1].a_hat)
        t0 = ordered[0][0]
        t = np.arange(0.0, ordered[-1][0] - t0 + 0.5 * period_s, period_s)
        T, n = len(t), len(ids)
        pos = np.full((T, n, 2), np.nan)
        cen = np.full((T, n, 2), np.nan)
        head, rho, alpha, theta = (np.full((T, n), np.nan) for _ in range(4))
        a_hat = np.full((T, n, m), np.nan, dtype=np.float32)
        k = 0
        latest: dict[str, StateMsg] = {}
        for i, ti in enumerate(t):
            while k < len(ordered) and ordered[k][0] - t0 <= ti + 1e-9:
                msg = ordered[k][1]
                if len(msg.a_hat) == m:
                    latest[msg.robot] = msg
                k += 1
            for r, msg in latest.items():
                j = col[r]
                pos[i, j], head[i, j] = msg.pose[:2], msg.pose[2]
                cen[i, j] = msg.centroid
                rho[i, j], alpha[i, j], theta[i, j] = msg.rho, msg.alpha, msg.theta
                a_hat[i, j] = msg.a_hat
        basis = GaussianBasis(np.asarray(means, dtype=float), sigma2)
        trace = cls(
            t=t,
            positions=pos,
            headings=head,
            rho=rho,
            alpha=alpha,
            theta=theta,
            pred_error=np.full((T, n), np.nan),
            a_hat=a_hat,
            c_a=np.full(T, np.nan),
            H=np.full(T, np.nan),
            rho_bar=_nanmean_rows(rho),
            switch_times=list(switch_times),
            region=np.asarray(region, dtype=float),
            means=np.asarray(means, dtype=float),
            sigma2=float(sigma2),
            true_a=[np.asarray(a, dtype=float) for a in true_a] if true_a else None,
            robot_ids=ids,
            centroids=cen,
            meta=dict(meta or {}),
        )
        for i in range(T):
            ok = ~np.isnan(a_hat[i, :, 0])
            if ok.any():
                trace.c_a[i] = metrics.consensus_error(a_hat[i, ok].astype(float))
                truth = trace.true_a_at(float(t[i]))
                if truth is not None:
                    trace.pred_error[i, ok] = relative_prediction_errors(
                        basis, pos[i, ok], a_hat[i, ok].astype(float), truth
                    )
        return trace


def _nanmean_rows(values: Array) -> Array:
    """Row means ignoring NaN; NaN for a row with no value (no warning)."""
    count = (~np.isnan(values)).sum(axis=1)
    total = np.nansum(values, axis=1)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def relative_prediction_errors(basis: Any, positions: Array, a_hats: Array, a: Array) -> Array:
    """Per robot |K(p_i)^T (a_i - a)| / phi(p_i) with the true phi (the paper's Fig. 3 (a))."""
    K = basis.K_many(np.asarray(positions, dtype=float))
    return np.abs(np.einsum("nm,nm->n", K, a_hats - a)) / (K @ a)


#: a robot's row for ``Recorder.record_rows``: true x, y, heading, centroid x, y, rho, alpha,
#: theta, then a_hat (m)
ROW_FIXED = 8


def report_row(report: Any, true_pose: Sequence[float]) -> Array:
    """One robot's tick as a ``Recorder`` row (see ROW_FIXED)."""
    st = report.result.steering
    cx, cy = report.msg.centroid
    head = (true_pose[0], true_pose[1], true_pose[2], cx, cy, st.rho, st.alpha, st.theta)
    return np.concatenate((head, report.result.state.a_hat))


class Recorder:
    """Fills a RunTrace tick by tick from a simulated fleet and summarises the run at the end.

    ``scen`` is a sim ``Scenario``, ``fleet`` a sim ``Fleet``; positions are the bases' true
    poses at the tick. H is computed every ``scen.H_every`` ticks and on the last one.
    """

    def __init__(self, scen: Any, fleet: Any, ticks: int) -> None:
        self.scen, self.fleet, self.ticks = scen, fleet, ticks
        n, m = len(fleet.robots), scen.params.basis.m
        self.t = np.arange(ticks) * scen.params.dt
        self.pos = np.zeros((ticks, n, 2))
        self.cen = np.zeros((ticks, n, 2))
        self.head, self.rho, self.alpha, self.theta, self.pred = (
            np.zeros((ticks, n)) for _ in range(5)
        )
        self.a_hat = np.zeros((ticks, n, m), dtype=np.float32)
        self.c_a, self.rho_bar = np.zeros(ticks), np.zeros(ticks)
        self.H = np.full(ticks, np.nan)
        self.nan_count = 0
        self._last_a_hats = np.zeros((n, m))
        self._H_key, self._H_last = b"", math.nan

    def record(self, k: int, reports: Sequence[Any]) -> None:
        """Tick ``k`` from the robots' TickReports (in fleet order) and the bases' true poses."""
        poses = [b.true_pose for b in self.fleet.bases]
        self.record_rows(
            k, np.array([report_row(r, p) for r, p in zip(reports, poses, strict=True)])
        )

    def record_rows(self, k: int, rows: Array) -> None:
        """Tick ``k`` from ``report_row`` rows, one per robot in fleet order: (n, ROW_FIXED + m)."""
        from adacov.runtime.coverage import metrics

        params, truth = self.scen.params, self.scen.truth
        poses, a_hats = rows[:, 0:3], rows[:, ROW_FIXED:]
        self.pos[k], self.head[k] = poses[:, :2], poses[:, 2]
        self.cen[k] = rows[:, 3:5]
        self.rho[k], self.alpha[k], self.theta[k] = rows[:, 5], rows[:, 6], rows[:, 7]
        self.a_hat[k] = a_hats
        self._last_a_hats = a_hats
        a = truth.a(float(self.t[k]))
        self.pred[k] = relative_prediction_errors(params.basis, poses[:, :2], a_hats, a)
        self.c_a[k] = metrics.consensus_error(a_hats)
        self.rho_bar[k] = metrics.rho_bar(self.rho[k])
        if k % self.scen.H_every == 0 or k == self.ticks - 1:
            # a parked fleet under an unchanged truth has the same H: skip the full partition
            key = poses[:, :2].tobytes() + np.asarray(a, dtype=np.float64).tobytes()
            if key != self._H_key:
                self._H_key = key
                self._H_last = metrics.coverage_cost(params.region, poses[:, :2], params.basis, a)
            self.H[k] = self._H_last
        # a sum is finite when every term is (the usual case: one reduction per array)
        for values in (a_hats, poses, self.rho[k]):
            if not math.isfinite(float(values.sum())):
                self.nan_count += int(np.count_nonzero(~np.isfinite(values)))

    def _per_switch(self) -> tuple[list[float], list[float | None], list[float]]:
        peaks: list[float] = []
        settle: list[float | None] = []
        decay: list[float] = []
        rho_min = self.scen.params.rho_min
        switches = self.scen.truth.switch_times
        for s, ts in enumerate(switches):
            end = switches[s + 1] if s + 1 < len(switches) else math.inf
            idx = np.flatnonzero((self.t >= ts - 1e-9) & (self.t < end - 1e-9))
            if not idx.size:
                continue
            window = self.rho_bar[idx]
            peak = int(np.argmax(window))
            peaks.append(float(window[peak]))
            below = np.flatnonzero(window[peak:] < 2.0 * rho_min)
            t_settle = float(self.t[idx[peak + below[0]]] - ts) if below.size else None
            settle.append(None if t_settle is None else round(t_settle, 6))
            c_window = self.c_a[idx]
            c_peak = float(c_window.max())
            decay.append(float(c_window[-1] / c_peak) if c_peak > 0 else 0.0)
        return peaks, settle, decay

    def finish(
        self, seed: int, wall_s: float, cpu_s: float | None = None
    ) -> tuple[RunTrace, dict[str, Any]]:
        from adacov.runtime.coverage import metrics

        scen, params = self.scen, self.scen.params
        final, a_hats = self.pos[-1], self._last_a_hats
        a = scen.truth.a(float(self.t[-1]))
        H_final = metrics.coverage_cost(params.region, final, params.basis, a)
        lloyd = metrics.lloyd(params.region, final, params.basis, a)
        H_lloyd = metrics.coverage_cost(params.region, lloyd, params.basis, a)
        peaks, settle, decay = self._per_switch()
        duration = self.ticks * params.dt
        summary = {
            "scenario": scen.name,
            "seed": seed,
            "robots": len(self.fleet.robots),
            "duration_s": duration,
            "wall_s": wall_s,
            "ticks": self.ticks,
            "robot_ticks": self.ticks * len(self.fleet.robots),
            "realtime_factor": duration / wall_s if wall_s > 0 else math.inf,
            "cpu_s": cpu_s,  # process CPU time: the speed without other processes' load
            "final_positions": final.tolist(),
            "final_headings": self.head[-1].tolist(),
            "rho_bar_final": float(self.rho_bar[-1]),
            "c_a_final": float(self.c_a[-1]),
            "c_a_peak": float(self.c_a.max()),
            "prediction_error_final": metrics.prediction_error(final, a_hats, a, params.basis),
            "H_final": H_final,
            "H_lloyd": H_lloyd,
            "H_ratio": H_final / H_lloyd if H_lloyd > 0 else math.nan,
            "switch_times": list(scen.truth.switch_times),
            "rho_bar_peak_after_switch": peaks,
            "settle_times_s": settle,
            "c_a_end_over_peak_per_switch": decay,
            "rho_min": params.rho_min,
            "H_every_ticks": scen.H_every,
            "nan_count": self.nan_count,
            "rejected": rejected_total(self.fleet.robots),
        }
        trace = RunTrace(
            t=self.t,
            positions=self.pos,
            headings=self.head,
            rho=self.rho,
            alpha=self.alpha,
            theta=self.theta,
            pred_error=self.pred,
            a_hat=self.a_hat,
            c_a=self.c_a,
            H=self.H,
            rho_bar=self.rho_bar,
            switch_times=list(scen.truth.switch_times),
            region=params.region.vertices,
            means=params.basis.means,
            sigma2=params.basis.sigma2,
            true_a=list(scen.truth.values),
            robot_ids=[r.robot_id for r in self.fleet.robots],
            centroids=self.cen,
            meta={
                "scenario": scen.name,
                "seed": seed,
                "rho_min": params.rho_min,
                "H_lloyd": H_lloyd,
                "H_every_ticks": scen.H_every,
            },
        )
        return trace, summary


def rejected_total(robots: Sequence[Any]) -> dict[str, int]:
    total: dict[str, int] = {}
    for robot in robots:
        for reason, count in robot.validator.rejected.items():
            total[reason] = total.get(reason, 0) + count
    return total
