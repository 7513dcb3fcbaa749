"""A run's per-tick record (``RunTrace``): what the simulator writes and every plot reads.

Saved as ``DIR/trace.npz`` (arrays) plus ``DIR/trace_meta.json`` (names, switching times, the
scenario). ``H`` may be NaN on ticks where it was not computed (the simulator computes it every
few ticks because it is a full Voronoi partition); plots skip NaN.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping, Sequence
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
#: the paper's quantities (tools/sim/quantities.py) and parking, per sample too; None in traces
#: that lack them (written before them, or without a known true density)
QUANTITIES = ("V", "V_H", "V_est", "V_steer", "a_err", "pred_visited", "J", "parked", "rho_min")
_ARRAYS = (*PER_SAMPLE, *QUANTITIES, "region", "means")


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
    V: Array | None = None  # (T,) V of (17), NaN where H was not computed
    V_H: Array | None = None  # (T,) its H part, H / 2
    V_est: Array | None = None  # (T, n) 1/2 a_tilde^T Gamma^-1 a_tilde
    V_steer: Array | None = None  # (T, n) 1/2 (alpha^2 + h theta^2)
    a_err: Array | None = None  # (T, n) |a_tilde_i|
    pred_visited: Array | None = None  # (T, n) Theorem 2's error over the points since the switch
    J: Array | None = None  # (T, n) each robot's share of H, NaN where not computed
    parked: Array | None = None  # (T, n) bool, Remark 2
    rho_min: Array | None = None  # (T, n) the parking radius, metres

    def set_quantities(self, q: Any) -> None:
        """Take the arrays of a ``quantities.PaperQuantities``."""
        for name in ("V", "V_H", "V_est", "V_steer", "a_err", "pred_visited"):
            setattr(self, name, getattr(q, name))

    @property
    def n(self) -> int:
        return int(self.positions.shape[1])

    def true_a_at(self, t: float) -> Array | None:
        """The true parameter vector holding at time t (held from the last switch)."""
        if not self.true_a:
            return None
        idx = int(np.searchsorted(np.asarray(self.switch_times), t, side="right")) - 1
        return self.true_a[max(idx, 0)]

    @classmethod
    def assemble(
        cls,
        series: Mapping[str, Array],
        *,
        region: Array,
        means: Array,
        sigma2: float,
        switch_times: Sequence[float],
        true_a: Sequence[Array] | None,
        robot_ids: Sequence[str],
        meta: Mapping[str, Any] | None = None,
    ) -> RunTrace:
        """The one constructor: per-sample ``series`` (``PER_SAMPLE`` names; those missing are
        NaN) and the run's setting. Sim, demo and recordings all build their trace here."""
        T, n = np.shape(series["positions"])[:2]
        shapes = {"t": (T,), "c_a": (T,), "H": (T,), "rho_bar": (T,), "centroids": (T, n, 2)}
        arrays = {
            k: np.asarray(series[k]) if k in series else np.full(shapes.get(k, (T, n)), np.nan)
            for k in PER_SAMPLE
        }
        return cls(
            **arrays,
            switch_times=[float(s) for s in switch_times],
            region=np.asarray(region, dtype=float),
            means=np.asarray(means, dtype=float),
            sigma2=float(sigma2),
            true_a=[np.asarray(a, dtype=float) for a in true_a] if true_a is not None else None,
            robot_ids=list(robot_ids),
            meta=dict(meta or {}),
            **{k: np.asarray(series[k]) for k in QUANTITIES if series.get(k) is not None},
        )

    def sliced(self, start: int) -> RunTrace:
        """The trace from sample ``start`` on: every per-sample array cut alike."""
        names = (*PER_SAMPLE, *QUANTITIES)
        cut = {k: getattr(self, k)[start:] for k in names if getattr(self, k) is not None}
        return dataclasses.replace(self, **cut)

    def first_full_sample(self, within_s: float = math.inf) -> int:
        """The first sample at which every robot had reported, or 0 if none did or it came
        later than ``within_s`` after the start (a listener hears robots one by one)."""
        full = np.flatnonzero(np.all(np.isfinite(self.positions), axis=(1, 2)))
        if not len(full) or self.t[full[0]] - self.t[0] > within_s:
            return 0
        return int(full[0])

    def fill_cost(
        self, region: Any, basis: Any, every: int, density: Callable[[int], Array | None]
    ) -> None:
        """H(t) (1) every ``every`` samples from the robots that reported, with ``density(i)``
        (the true a at sample i, or None: the mean of the reporting robots' a_hat)."""
        from adacov.runtime.coverage.metrics import coverage_cost

        for i in range(0, len(self.t), max(1, every)):
            ok = np.all(np.isfinite(self.positions[i]), axis=1)
            if not ok.any():
                continue
            a = density(i)
            if a is None:
                a = np.nanmean(self.a_hat[i, ok].astype(float), axis=0)
            self.H[i] = coverage_cost(region, self.positions[i, ok], basis, np.asarray(a))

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
        series = {"t": t, "positions": pos, "headings": head, "centroids": cen, "a_hat": a_hat}
        trace = cls.assemble(
            {**series, "rho": rho, "alpha": alpha, "theta": theta, "rho_bar": _nanmean_rows(rho)},
            region=region,
            means=means,
            sigma2=sigma2,
            switch_times=switch_times,
            true_a=true_a,
            robot_ids=ids,
            meta=meta,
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
