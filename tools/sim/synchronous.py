"""The synchronous simulator (``adacov sim``'s default engine): the fleet stepped as one.

Each step every robot reads its loopback base and light (the drivers of the per-robot engine,
seeded alike), then ``coverage.fleet.fleet_tick`` computes every cell from this step's positions
and every consensus term from the previous step's estimates, and every base is driven. No bus,
no messages: what a robot would receive is the arrays themselves (docs/algorithm.md,
"Simulator"). The run is deterministic for a seed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from types import SimpleNamespace
from typing import Any

import numpy as np
import numpy.typing as npt

from adacov.drivers.base import world_pose
from adacov.runtime.coverage.fleet import FleetTick, fleet_tick
from adacov.runtime.coverage.fleet_cells import FleetCellCache
from adacov.runtime.coverage.fleet_estimator import FleetEstimate
from adacov.runtime.coverage.steering import saturate
from adacov.tools.sim.recorder import ROW_FIXED, Recorder
from adacov.tools.sim.scenario import Scenario, SimClock, make_drivers, robot_ids

FloatArray = npt.NDArray[np.float64]


class SyncFleet:
    """The drivers and coverage state of the robots ``own`` (default: all) of a fleet: their
    estimates, parking and theta, and the whole fleet's estimates of the last step."""

    def __init__(self, scen: Scenario, seed: int, own: Sequence[int] | None = None) -> None:
        self.scen, self.params = scen, scen.params
        self.clock = SimClock()
        poses = scen.start_poses(seed)
        n, m = len(poses), self.params.basis.m
        self.ids = robot_ids(n)
        self.own = np.arange(n) if own is None else np.asarray(own, dtype=np.intp)
        drivers = [make_drivers(scen, seed, i, self.clock, poses[i]) for i in self.own.tolist()]
        self.bases = [b for b, _ in drivers]
        self.lights = [light for _, light in drivers]
        for dev in (*self.bases, *self.lights):
            dev.open()
        c = len(self.own)
        self.estimate = FleetEstimate.initial(c, m, self.params.beta)
        self.a_all = np.full((n, m), self.params.beta)  # every robot's a_hat, last step
        self.cache = FleetCellCache(self.params.region, self.params.basis, c)
        self.parked = np.zeros(c, dtype=bool)
        self.theta_prev = np.full(c, math.nan)  # NaN: at rest (no theta to continue)
        self.bad_light = 0

    def sense(self, k: int) -> tuple[FloatArray, FloatArray]:
        """Step k at t = k dt: the own robots' poses (odometry, region frame) and readings
        (NaN for a bad one)."""
        self.clock.t = k * self.params.dt
        poses = np.array([world_pose((0.0, 0.0, 0.0), b.read()) for b in self.bases])
        lux = np.array([light.read().lux for light in self.lights])
        bad = ~(np.isfinite(lux) & (lux >= 0))
        self.bad_light += int(np.count_nonzero(bad))
        return poses.reshape(-1, 3), np.where(bad, math.nan, lux)  # lux_per_unit 1

    def act(self, poses: FloatArray, phi: FloatArray) -> FleetTick:
        """The tick of the own robots among the fleet at ``poses`` (n, 3); drive them."""
        tick = fleet_tick(
            self.params, self.estimate, poses, phi, self.parked, self.theta_prev, self.cache,
            self.own, self.a_all,
        )  # fmt: skip
        for j, (st, base) in enumerate(zip(tick.steering, self.bases, strict=True)):
            if not (math.isfinite(st.u) and math.isfinite(st.omega)):
                who = self.ids[int(self.own[j])]
                raise RuntimeError(f"{who}: non-finite command ({st.u}, {st.omega})")
            base.drive(*saturate(st.u, st.omega, base.v_max_m_s, base.omega_max_rad_s))
        self.estimate = tick.estimate
        self.parked = np.array([st.parked for st in tick.steering], dtype=bool)
        self.theta_prev = np.array([math.nan if st.parked else st.theta for st in tick.steering])
        return tick

    def step(self, k: int) -> FleetTick:
        """Step k of a fleet that is all here: sense, tick, drive."""
        poses, phi = self.sense(k)
        tick = self.act(poses, phi)
        self.a_all = tick.estimate.a_hat
        return tick

    def rows(self, tick: FleetTick) -> FloatArray:
        """The step as ``Recorder`` rows of the own robots: true poses, then the tick's values."""
        m = self.params.basis.m
        rows = np.empty((len(self.bases), ROW_FIXED + m))
        rows[:, 0:3] = [b.true_pose for b in self.bases]
        rows[:, 3:5] = tick.centroid
        rows[:, 5:ROW_FIXED] = [
            (st.rho, st.alpha, st.theta, st.rho_min, float(st.parked)) for st in tick.steering
        ]
        rows[:, ROW_FIXED:] = tick.estimate.a_hat
        return rows

    def close(self) -> None:
        for dev in (*self.bases, *self.lights):
            dev.close()


def fleet_holders(ids: Sequence[str]) -> Any:
    """What ``Recorder`` reads of a fleet: robot ids, no bus (so no rejections)."""
    none = SimpleNamespace(rejected={})
    return SimpleNamespace(robots=[SimpleNamespace(robot_id=r, validator=none) for r in ids])


def simulate_synchronous(
    scen: Scenario,
    seed: int,
    recorder_for: Callable[[Any, int], Recorder],
    progress: Callable[[int, int], None] | None = None,
) -> tuple[Recorder, float, float]:
    """Run the scenario in one process; (filled recorder, wall s, CPU s of the stepping loop)."""
    dt = scen.params.dt
    ticks = int(round(scen.duration_s / dt))
    fleet = SyncFleet(scen, seed)
    rec = recorder_for(fleet_holders(fleet.ids), ticks)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        for k in range(ticks):
            tick = fleet.step(k)
            rec.record_rows(k, fleet.rows(tick))
            if progress is not None and (k % 10 == 9 or k == ticks - 1):
                progress(k + 1, ticks)
    finally:
        fleet.close()
    return rec, time.perf_counter() - wall0, time.process_time() - cpu0
