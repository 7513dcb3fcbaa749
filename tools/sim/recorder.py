"""The simulator's recorder: fills a RunTrace tick by tick and summarises the run (summary.json).

``adacov demo`` feeds it a trace resampled from received states, so both commands report the same
fields computed the same way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from adacov.tools.sim.quantities import floors, park_switches, summary_fields
from adacov.tools.sim.trace import PER_SAMPLE, Array, RunTrace, relative_prediction_errors

#: a robot's row for ``Recorder.record_rows``: true x, y, heading, centroid x, y, rho, alpha,
#: theta, rho_min, parked (0/1), then a_hat (m)
ROW_FIXED = 10
#: the local Lloyd from the final positions: at most LLOYD_MAX_ITER steps and LLOYD_BUDGET
#: cell updates (n robots: LLOYD_BUDGET / n steps), so a fleet of 500 does not take minutes
LLOYD_MAX_ITER, LLOYD_BUDGET = 5000, 200_000
#: multi-start Lloyd starts for the summary's H_best (scenario ``record.lloyd_starts``)
LLOYD_STARTS = 4


def report_rows(reports: Sequence[Any], true_poses: Sequence[Sequence[float]]) -> Array:
    """The robots' ticks as ``Recorder`` rows (see ROW_FIXED), one per report: (n, ROW_FIXED + m),
    filled in two array assignments rather than one concatenation per robot."""
    heads = []
    for report, (x, y, psi) in zip(reports, true_poses, strict=True):
        st = report.result.steering
        cx, cy = report.msg.centroid
        heads.append((x, y, psi, cx, cy, st.rho, st.alpha, st.theta, st.rho_min, float(st.parked)))
    m = len(reports[0].result.state.a_hat) if reports else 0
    rows = np.empty((len(heads), ROW_FIXED + m))
    if heads:
        rows[:, :ROW_FIXED] = heads
        rows[:, ROW_FIXED:] = [report.result.state.a_hat for report in reports]
    return rows


class Recorder:
    """Fills a RunTrace tick by tick from a simulated fleet and summarises the run at the end.

    ``scen`` is a sim ``Scenario``, ``fleet`` a sim ``Fleet``; positions are the bases' true
    poses at the tick. H is computed every ``scen.H_every`` ticks and on the last one.
    """

    def __init__(self, scen: Any, fleet: Any, ticks: int) -> None:
        self.scen, self.fleet, self.ticks = scen, fleet, ticks
        n, m = len(fleet.robots), scen.params.basis.m
        self.t = np.arange(ticks) * scen.params.dt
        self.positions = np.zeros((ticks, n, 2))
        self.centroids = np.zeros((ticks, n, 2))
        self.headings, self.rho, self.alpha, self.theta, self.pred_error = (
            np.zeros((ticks, n)) for _ in range(5)
        )
        self.a_hat = np.zeros((ticks, n, m), dtype=np.float32)
        self.c_a, self.rho_bar = np.zeros(ticks), np.zeros(ticks)
        self.H = np.full(ticks, np.nan)
        self.J = np.full((ticks, n), np.nan)
        self.rmin = np.full((ticks, n), np.nan)
        self.parked: Array | None = np.zeros((ticks, n), dtype=bool)
        self.nan_count = 0
        self._last_a_hats = np.zeros((n, m))
        self._H_key, self._H_last = b"", math.nan
        self._J_last = np.full(n, np.nan)

    def record(self, k: int, reports: Sequence[Any]) -> None:
        """Tick ``k`` from the robots' TickReports (in fleet order) and the bases' true poses."""
        self.record_rows(k, report_rows(reports, [b.true_pose for b in self.fleet.bases]))

    def record_rows(self, k: int, rows: Array) -> None:
        """Tick ``k`` from ``report_rows``: one row per robot in fleet order, (n, ROW_FIXED + m)."""
        from adacov.runtime.coverage import metrics

        params, truth = self.scen.params, self.scen.truth
        poses, a_hats = rows[:, 0:3], rows[:, ROW_FIXED:]
        self.positions[k], self.headings[k] = poses[:, :2], poses[:, 2]
        self.centroids[k] = rows[:, 3:5]
        self.rho[k], self.alpha[k], self.theta[k] = rows[:, 5], rows[:, 6], rows[:, 7]
        self.rmin[k] = rows[:, 8]
        if self.parked is not None:
            self.parked[k] = rows[:, 9] > 0.5
        self.a_hat[k] = a_hats
        self._last_a_hats = a_hats
        a = truth.a(float(self.t[k]))
        self.pred_error[k] = relative_prediction_errors(params.basis, poses[:, :2], a_hats, a)
        self.c_a[k] = metrics.consensus_error(a_hats)
        self.rho_bar[k] = metrics.rho_bar(self.rho[k])
        if k % self.scen.H_every == 0 or k == self.ticks - 1:
            # a parked fleet under an unchanged truth has the same H: skip the full partition
            key = poses[:, :2].tobytes() + np.asarray(a, dtype=np.float64).tobytes()
            if key != self._H_key:
                self._H_key = key
                self._J_last = metrics.cell_costs(params.region, poses[:, :2], params.basis, a)
                self._H_last = float(self._J_last.sum())
            self.H[k], self.J[k] = self._H_last, self._J_last
        # a sum is finite when every term is (the usual case: one reduction per array)
        for values in (a_hats, poses, self.rho[k]):
            if not math.isfinite(float(values.sum())):
                self.nan_count += int(np.count_nonzero(~np.isfinite(values)))

    def _rho_min_bar(self) -> Array:
        """(T,) the robots' mean parking radius; where not recorded, that of an average cell."""
        params = self.scen.params
        n = max(self.rmin.shape[1], 1)
        default = params.parking_radius(params.region.area / n)
        rows = np.isfinite(self.rmin).any(axis=1)
        out = np.full(len(self.t), default)
        out[rows] = np.nanmean(self.rmin[rows], axis=1)
        return out

    def quantities(self) -> Any:
        """The paper's quantities of the run (tools/sim/quantities.py)."""
        from adacov.tools.sim.quantities import paper_quantities

        params = self.scen.params
        return paper_quantities(
            self.t,
            self.positions,
            self.a_hat,
            self.alpha,
            self.theta,
            self.H,
            a_at=self.scen.truth.a,
            switch_times=self.scen.truth.switch_times,
            basis=params.basis,
            Gamma=params.Gamma,
            h=params.h,
        )

    def _floor_series(self, q: Any) -> dict[str, Array]:
        return {
            "c_a": self.c_a,
            "prediction_error": np.nanmean(self.pred_error, axis=1),
            "prediction_error_visited": np.nanmean(q.pred_visited, axis=1),
            "rho_bar": self.rho_bar,
        }

    def _switch_counts(self) -> dict[str, Any]:
        """Parked <-> moving switches per robot (None when the run did not record parking)."""
        counts = park_switches(self.parked)
        if counts is None:
            return {"park_switches_per_robot": None}
        return {
            "park_switches_per_robot": counts,
            "park_switches_mean": float(np.mean(counts)) if counts else 0.0,
            "park_switches_max": int(max(counts)) if counts else 0,
        }

    def _H_best(self, seed: int, a: Array, H_lloyd: float) -> tuple[float, int]:
        """(H_best, starts): the lower of H_lloyd and a seeded multi-start Lloyd's H."""
        from adacov.runtime.coverage import metrics

        params = self.scen.params
        starts = int(getattr(self.scen, "lloyd_starts", LLOYD_STARTS))
        if starts <= 0:
            return H_lloyd, 0
        n = len(self.fleet.robots)
        _, H_multi = metrics.best_lloyd(params.region, params.basis, a, n, starts=starts, seed=seed)
        return min(H_lloyd, H_multi), starts

    def _per_switch(self) -> tuple[list[float], list[float | None], list[float]]:
        peaks: list[float] = []
        settle: list[float | None] = []
        decay: list[float] = []
        rho_min = self._rho_min_bar()
        switches = self.scen.truth.switch_times
        for s, ts in enumerate(switches):
            end = switches[s + 1] if s + 1 < len(switches) else math.inf
            idx = np.flatnonzero((self.t >= ts - 1e-9) & (self.t < end - 1e-9))
            if not idx.size:
                continue
            window = self.rho_bar[idx]
            peak = int(np.argmax(window))
            peaks.append(float(window[peak]))
            below = np.flatnonzero(window[peak:] < 2.0 * rho_min[idx][peak:])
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
        final, a_hats = self.positions[-1], self._last_a_hats
        a = scen.truth.a(float(self.t[-1]))
        H_final = metrics.coverage_cost(params.region, final, params.basis, a)
        n_robots = max(len(self.fleet.robots), 1)
        steps = min(LLOYD_MAX_ITER, int(LLOYD_BUDGET / n_robots))  # a cell-step budget
        lloyd = metrics.lloyd(params.region, final, params.basis, a, max_iter=steps)
        H_lloyd = metrics.coverage_cost(params.region, lloyd, params.basis, a)
        H_best, starts = self._H_best(seed, a, H_lloyd)
        peaks, settle, decay = self._per_switch()
        q = self.quantities()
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
            "final_headings": self.headings[-1].tolist(),
            "rho_bar_final": float(self.rho_bar[-1]),
            "c_a_final": float(self.c_a[-1]),
            "c_a_peak": float(self.c_a.max()),
            "prediction_error_final": metrics.prediction_error(final, a_hats, a, params.basis),
            "H_final": H_final,
            "H_lloyd": H_lloyd,
            "H_ratio": H_final / H_lloyd if H_lloyd > 0 else math.nan,
            "H_best": H_best,  # min of H_lloyd and a multi-start Lloyd (lloyd_starts starts)
            "H_best_ratio": H_final / H_best if H_best > 0 else math.nan,
            "lloyd_starts": starts,
            "switch_times": list(scen.truth.switch_times),
            "rho_bar_peak_after_switch": peaks,
            "settle_times_s": settle,
            "c_a_end_over_peak_per_switch": decay,
            "rho_min": params.rho_min,
            "rho_min_cell": params.rho_min_cell,
            "rho_min_final_mean": float(self._rho_min_bar()[-1]),
            "H_every_ticks": scen.H_every,
            "nan_count": self.nan_count,
            **summary_fields(q, self.t, self.theta, scen.truth.switch_times),
            **self._switch_counts(),
            **floors(self.t, self._floor_series(q), scen.truth.switch_times),
            "rejected": rejected_total(self.fleet.robots),
        }
        extra = {"J": self.J, "parked": self.parked, "rho_min": self.rmin}
        trace = RunTrace.assemble(
            {**{k: getattr(self, k) for k in PER_SAMPLE}, **extra},
            region=params.region.vertices,
            means=params.basis.means,
            sigma2=params.basis.sigma2,
            switch_times=scen.truth.switch_times,
            true_a=scen.truth.values,
            robot_ids=[r.robot_id for r in self.fleet.robots],
            meta={
                "scenario": scen.name,
                "seed": seed,
                "rho_min": params.rho_min,
                "H_lloyd": H_lloyd,
                "H_best": H_best,
                "H_every_ticks": scen.H_every,
                "Gamma": params.Gamma.tolist(),
                "h": params.h,
            },
        )
        trace.set_quantities(q)
        return trace, summary


def rejected_total(robots: Sequence[Any]) -> dict[str, int]:
    total: dict[str, int] = {}
    for robot in robots:
        for reason, count in robot.validator.rejected.items():
            total[reason] = total.get(reason, 0) + count
    return total
