"""The demo's results: a RunTrace from the received states, the summary of ``adacov sim``, plots.

The summary is computed by the simulator's own code (``sim.recorder.Recorder.finish``) fed with
the trace resampled from the states the demo received, so both commands report the same fields
computed the same way. Time zero is the daemons' shared epoch (the light's time zero).
"""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from adacov.tools.sim.recorder import Recorder
from adacov.tools.sim.trace import PER_SAMPLE, RunTrace

#: the coverage cost H (a full Voronoi partition) every this many samples of the trace
H_EVERY = 10


class TraceRecorder(Recorder):
    """A Recorder whose tick-by-tick arrays come from a RunTrace instead of a simulation."""

    def __init__(self, trace: RunTrace, scen: Any, rejected: dict[str, int]) -> None:
        # Recorder sums the robots' validator counts: the fleet total rides on the first one
        holders = [
            SimpleNamespace(
                robot_id=r, validator=SimpleNamespace(rejected=Counter(rejected if i == 0 else {}))
            )
            for i, r in enumerate(trace.robot_ids)
        ]
        super().__init__(scen, SimpleNamespace(robots=holders), len(trace.t))
        for name in PER_SAMPLE:
            if getattr(trace, name) is not None:
                setattr(self, name, getattr(trace, name))
        self._last_a_hats = trace.a_hat[-1].astype(float)
        self.parked = None  # received states do not say whether a robot was parked


def build_trace(
    cfg: Any, truth: Any, states: list[tuple[float, float, Any]], t_epoch: float
) -> Any:
    """Resample (receive time, wall time, StateMsg) onto the control period, t = 0 at the epoch."""
    recv = [(t - t_epoch, msg) for t, _, msg in states]
    offset = min(t for t, _ in recv)
    params = cfg.params
    trace = RunTrace.from_states(
        recv,
        region=params.region.vertices,
        means=params.basis.means,
        sigma2=params.basis.sigma2,
        switch_times=[ts - offset for ts in truth.switch_times],  # from_states starts at 0
        true_a=truth.values,
        period_s=params.dt,
        meta={"scenario": "lab-demo", "fleet": cfg.fleet, "time_zero": "epoch"},
    )
    trace.t = trace.t + offset
    trace.switch_times = list(truth.switch_times)
    trace.fill_cost(params.region, params.basis, H_EVERY, lambda i: truth.a(float(trace.t[i])))
    return trace


def summarize(
    cfg: Any, truth: Any, trace: RunTrace, wall_s: float, rejected: dict[str, int], nan: int
) -> dict[str, Any]:
    scen = SimpleNamespace(name="lab-demo", params=cfg.params, truth=truth, H_every=H_EVERY)
    rec = TraceRecorder(trace.sliced(trace.first_full_sample()), scen, rejected)
    _, summary = rec.finish(seed=0, wall_s=wall_s)  # with the paper's quantities
    summary["robots"] = trace.n
    summary["robot_ticks"] = summary["ticks"] * trace.n
    summary["duration_s"] = float(trace.t[-1]) if len(trace.t) else 0.0
    summary["realtime_factor"] = summary["duration_s"] / wall_s if wall_s > 0 else math.nan
    summary["nan_count"] = nan
    summary["robot_ids"] = trace.robot_ids
    summary["min_separation_m"] = min_separation(trace.positions)
    return summary


def min_separation(positions: Any) -> float:
    """The smallest centre distance between any two robots over the run (NaN: fewer than 2)."""
    import numpy as np

    pos = np.asarray(positions, dtype=float)  # (T, n, 2)
    if pos.ndim != 3 or pos.shape[1] < 2:
        return math.nan
    gaps = np.linalg.norm(pos[:, :, None, :] - pos[:, None, :, :], axis=-1)
    i, j = np.triu_indices(pos.shape[1], k=1)
    pairs = gaps[:, i, j]
    return float(np.nanmin(pairs)) if np.isfinite(pairs).any() else math.nan


def write_results(
    out: Path,
    cfg: Any,
    states: list[tuple[float, float, Any]],
    t_epoch: float,
    wall_s: float,
    rejected: dict[str, int],
    nan: int,
    *,
    plots: bool = True,
) -> dict[str, Any] | None:
    """Write DIR/trace.npz, DIR/summary.json and the PNGs; returns the summary (None: no data)."""
    from adacov.runtime.truth import TrueDensity

    if not states:
        print("no state message was received: nothing to summarise")
        return None
    truth = TrueDensity.from_config(cfg.truth, cfg.params.basis, "truth")
    trace = build_trace(cfg, truth, states, t_epoch)
    summary = summarize(cfg, truth, trace, wall_s, rejected, nan)
    from adacov.tools.sim.quantities import trace_quantities

    q = trace_quantities(trace, cfg.params.Gamma, cfg.params.h)
    if q is not None:
        trace.set_quantities(q)
    out.mkdir(parents=True, exist_ok=True)
    trace.save(out)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if plots:
        from adacov.tools.plots.figures import plot_cost, plot_fig3, plot_map
        from adacov.tools.plots.paper import plot_lyapunov
        from adacov.tools.plots.recorded import plot_fig4

        plot_fig3(trace, out / "fig3.png")
        plot_fig4(trace, out / "fig4.png")
        plot_lyapunov(trace, out / "lyapunov.png")
        plot_cost(trace, out / "cost.png")
        plot_map(trace, out / "map.png", truth_a=truth.a(float(trace.t[-1])))
    return summary
