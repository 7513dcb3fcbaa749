"""``adacov bench robust``: four honest robots of the ``lab`` scenario (trimmed consensus, as the
daemons' fleet files run it) and one faulty robot that publishes a bad estimate for 20 s.

Modes: ``a_max`` (every entry at the upper bound), ``beta`` (every entry at the lower bound),
``random`` (uniform in [beta, a_max], new each tick). Measured per mode: the honest estimates'
range, the honest robots' rho_bar while the faulty one runs, and how long after it stops the
honest fleet's H is back within 5 % of its value before the fault.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

FAULT_AT_S, FAULT_FOR_S, AFTER_S = 30.0, 20.0, 55.0  # the lab's light moves at 108 s
MODES = ("a_max", "beta", "random")


def _faulty_message(robot: Any, mode: str, rng: np.random.Generator) -> None:
    """Replace what ``robot`` publishes: its estimate becomes the fault's."""
    build, p = robot._message, robot.params

    def message(*args: Any, **kwargs: Any) -> Any:
        msg = build(*args, **kwargs)
        m = p.basis.m
        a = {"a_max": np.full(m, p.a_max), "beta": np.full(m, p.beta)}.get(mode)
        a = rng.uniform(p.beta, p.a_max, m) if a is None else a
        return dataclasses.replace(msg, a_hat=tuple(a.tolist()))

    robot._message = message


def run_mode(mode: str, quick: bool) -> dict[str, Any]:
    from adacov.runtime.coverage.metrics import coverage_cost
    from adacov.tools.sim.scenario import build_fleet, load_scenario, make_robot

    scen = load_scenario("lab")
    scen.params = dataclasses.replace(scen.params, trim_f=1)
    fleet = build_fleet(scen, seed=0)
    from adacov.runtime.local_bus import LocalBus

    faulty, _ = make_robot(scen, 7, 0, "faulty", fleet.clock, LocalBus(fleet.hub))
    _faulty_message(faulty, mode, np.random.default_rng(1))
    dt, p = scen.params.dt, scen.params
    ticks = int(round((FAULT_AT_S + FAULT_FOR_S + AFTER_S) / dt))
    H, rho_fault, lo, hi = [], [], np.inf, -np.inf
    for k in range(ticks):
        t = k * dt
        fleet.clock.t = t
        if abs(t - FAULT_AT_S) < dt / 2:
            faulty.open()
        if abs(t - (FAULT_AT_S + FAULT_FOR_S)) < dt / 2:
            faulty.close()  # its token goes: the honest robots drop it at once
        reports = [r.tick() for r in fleet.robots]
        if FAULT_AT_S <= t < FAULT_AT_S + FAULT_FOR_S:
            faulty.tick()
            rho_fault.append(float(np.mean([r.result.steering.rho for r in reports])))
        a = np.array([r.result.state.a_hat for r in reports])
        lo, hi = min(lo, float(a.min())), max(hi, float(a.max()))
        positions = np.array([r.pose[:2] for r in reports])
        H.append(coverage_cost(p.region, positions, p.basis, scen.truth.a(t)))
    for r in fleet.robots:
        r.close()
    return _summary(np.array(H), rho_fault, lo, hi, dt, p)


def _summary(H: Any, rho_fault: list[float], lo: float, hi: float, dt: float, p: Any) -> dict:
    before = float(H[int(FAULT_AT_S / dt) - 1])
    end = int((FAULT_AT_S + FAULT_FOR_S) / dt)
    within = np.abs(H[end:] / before - 1.0) <= 0.05
    # recovered: from some tick on, H stays within 5 % to the end of the run
    bad = np.flatnonzero(~within)
    back = 0.0 if bad.size == 0 else (bad[-1] + 1) * dt
    recovered = bad.size == 0 or bad[-1] + 1 < within.size
    return {
        "H_before": before,
        "H_worst_during": float(H[int(FAULT_AT_S / dt) : end].max()),
        "recovered_after_s": float(back) if recovered else None,
        "rho_bar_max_during_m": float(max(rho_fault)),
        "a_hat_min": lo,
        "a_hat_max": hi,
        "in_bounds": bool(lo >= p.beta - 1e-12 and hi <= p.a_max + 1e-12),
    }


def run(quick: bool) -> dict[str, Any]:
    results = {mode: run_mode(mode, quick) for mode in MODES}
    rows = []
    for mode, r in results.items():
        rows.append(
            (f"faulty {mode}: honest a_hat in [beta, a_max]", str(r["in_bounds"]), "", "True")
        )
        rows.append(
            (
                f"faulty {mode}: honest rho_bar max, fault on",
                r["rho_bar_max_during_m"],
                "m",
                "< 0.1",
            )
        )
        back = r["recovered_after_s"]
        rows.append(
            (
                f"faulty {mode}: H within 5 % after the stop",
                back if back is not None else "never",
                "s",
                "<= 60",
            )
        )
    return {"rows": rows, "json": results}
