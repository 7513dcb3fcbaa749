"""``adacov bench robust-fleet``: ``bench robust``'s targets with daemons over zenoh, not the sim.

Four honest loopback daemons over mutual TLS with the access control (trimmed consensus,
``trim_f: 1``, as the fleet files ship) and a faulty fifth robot: a session of the bench holding
the valid robot certificate of ``loop-5`` that declares its liveliness token and publishes a
well-formed state at 10 Hz, parked at the point of the region farthest from the honest robots,
whose estimate is (a) every entry at a_max, (b) every entry at beta, (c) uniform in
[beta, a_max], new each period, and, as the control, (d) the honest robots' mean (a robot that
agrees: what its body alone does to the fleet). Per mode, on one fleet in turn: honest ρ̄ and H
(eq. 1 with the true density, the honest robots' positions) before, the honest estimates'
range and ρ̄ while the faulty robot runs for 20 s, and how long after it stops H stays back
within 5 % of its value before.
"""

from __future__ import annotations

import dataclasses
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

FLEET, N, FAULTY = "robust", 4, "loop-5"
MODES = ("a_max", "beta", "random", "agreeing")
SAMPLE_S = 0.25


@dataclasses.dataclass(frozen=True)
class Timing:
    before_s: float
    fault_s: float
    after_s: float


def timing(quick: bool) -> Timing:
    return Timing(5.0, 5.0, 20.0) if quick else Timing(10.0, 20.0, 60.0)


class FaultyRobot:
    """loop-5's session: its token, and a state every 0.1 s with the mode's estimate."""

    def __init__(self, bus: Any, template: Any, pose: tuple[float, float], mode: str) -> None:
        self.bus, self.template, self.pose, self.mode = bus, template, pose, mode
        self.rng = np.random.default_rng(1)
        self.honest_mean: Any = None  # mode "agreeing": set by the bench each sample
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="faulty", daemon=True)

    def a_hat(self, beta: float, a_max: float, m: int) -> Any:
        if self.mode == "a_max":
            return np.full(m, a_max)
        if self.mode == "beta":
            return np.full(m, beta)
        if self.mode == "random":
            return self.rng.uniform(beta, a_max, m)
        return np.clip(self.honest_mean, beta, a_max)

    def start(self, beta: float, a_max: float) -> None:
        from adacov.runtime.messages import alive_key

        self._bounds = (beta, a_max)
        self._token = self.bus.declare_token(alive_key(FLEET, FAULTY))
        self._thread.start()

    def _run(self) -> None:
        from adacov.runtime.messages import encode_state, state_key

        x, y = self.pose
        t0 = time.monotonic()
        while not self._stop.is_set():
            a = self.a_hat(*self._bounds, len(self.template.a_hat))
            msg = dataclasses.replace(
                self.template,
                robot=FAULTY,
                seq=self.sent + 1,
                stamp_s=time.time(),
                pose=(x, y, 0.0),
                velocity=(0.0, 0.0),
                a_hat=tuple(float(v) for v in a),
                centroid=(x, y),
                rho=0.0,
                neighbours=(),
                suspects=(),
            )
            self.bus.put(state_key(FLEET, FAULTY), encode_state(FLEET, msg))
            self.sent += 1
            self._stop.wait(max(0.0, t0 + 0.1 * self.sent - time.monotonic()))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self._token.undeclare()  # its token goes: the honest robots drop it at once


def farthest_point(region: Any, positions: Any, step_m: float = 0.1) -> tuple[float, float]:
    """The point of a grid over the region farthest from every honest robot."""
    from shapely.geometry import Point, Polygon

    poly = Polygon(region.vertices)
    x0, y0, x1, y1 = poly.bounds
    xs, ys = np.meshgrid(np.arange(x0, x1, step_m), np.arange(y0, y1, step_m))
    grid = np.column_stack([xs.ravel(), ys.ravel()])
    inside = np.array([poly.buffer(-0.3).contains(Point(p)) for p in grid])
    grid = grid[inside]
    d = np.min(np.linalg.norm(grid[:, None, :] - positions[None, :, :], axis=2), axis=1)
    best = grid[int(np.argmax(d))]
    return float(best[0]), float(best[1])


class Fleet:
    """The four honest daemons (secured, one shared epoch for the light) and the truth."""

    def __init__(self, folder: Path) -> None:
        from adacov.runtime.daemon_config import load_daemon_config
        from adacov.runtime.truth import TrueDensity
        from adacov.tools.demo.fleet import (
            Processes,
            endpoint,
            fleet_config,
            free_ports,
            make_fleet_ca,
            write_config,
        )

        self.folder, self.seed = folder, free_ports(1)[0]
        self.ids = [f"loop-{i + 1}" for i in range(N)]
        self.roster = [*self.ids, FAULTY]
        make_fleet_ca(folder / "certs", FLEET, self.roster)
        security = {"dir": "certs", "robots": self.roster}
        cfg = fleet_config(
            n=N,
            ports=free_ports(N),
            seeds=[endpoint(self.seed, secure=True)],
            fleet=FLEET,
            security=security,
            switch_at_s=1e5,  # the light stays put: H moves only through the fault
        )
        self.config = write_config(folder / f"{FLEET}.yaml", cfg)
        dc = load_daemon_config(self.config, self.ids[0])
        self.params = dc.params
        assert dc.truth is not None, "the loopback fleet file has a truth section"
        self.truth = TrueDensity.from_config(dc.truth, self.params.basis)
        self.procs = Processes(folder / "logs")

    def session(self, identity: str) -> Any:
        from adacov.tools.demo.fleet import observer_bus

        certs = self.folder / "certs"
        return observer_bus(
            self.seed, certs=certs, fleet=FLEET, robots=self.roster, identity=identity
        )

    def joined(self, identity: str) -> Any:
        """A session that dials the observer's (it meets the daemons by gossip)."""
        from adacov.runtime.zenoh_bus import BusSettings, ZenohBus
        from adacov.tools.demo.fleet import endpoint, member_security

        sec = member_security(self.folder / "certs", FLEET, identity, self.roster)
        return ZenohBus(BusSettings(connect=(endpoint(self.seed, secure=True),), security=sec))

    def start(self) -> float:
        from adacov.tools.demo.fleet import daemon_cmd

        epoch = time.time()
        for r in self.ids:
            self.procs.start(r, daemon_cmd(self.config, r, epoch=epoch))
        return epoch


def sample(fleet: Fleet, states: dict[str, Any], t_light: float) -> dict[str, Any] | None:
    """ρ̄, H, the estimates' range and the suspects of the honest robots, or None if one is
    missing."""
    from adacov.runtime.coverage.metrics import coverage_cost

    honest = [states.get(r) for r in fleet.ids]
    if any(m is None for m in honest):
        return None
    a = np.array([m.a_hat for m in honest])
    positions = np.array([m.pose[:2] for m in honest])
    p = fleet.params
    H = coverage_cost(p.region, positions, p.basis, fleet.truth.a(t_light))
    return {
        "rho_bar": float(np.mean([m.rho for m in honest])),
        "H": H,
        "a_min": float(a.min()),
        "a_max": float(a.max()),
        "a_mean": a.mean(axis=0),
        "suspecting": sum(FAULTY in m.suspects for m in honest),
        "peers_max": max(m.peers for m in honest),
    }


def watch(fleet: Fleet, obs: Any, seconds: float, epoch: float, faulty: Any = None) -> list:
    """Samples every SAMPLE_S for ``seconds``; (time since the phase began, sample)."""
    out, t0 = [], time.monotonic()
    while (t := time.monotonic() - t0) < seconds:
        s = sample(fleet, obs.fresh(0.5), time.time() - epoch)
        if s is not None:
            out.append((t, s))
            if faulty is not None:
                faulty.honest_mean = s["a_mean"]
        time.sleep(SAMPLE_S)
    return out


def run_mode(fleet: Fleet, obs: Any, mode: str, tm: Timing, epoch: float) -> dict[str, Any]:
    before = watch(fleet, obs, tm.before_s, epoch)
    H_before = float(np.median([s["H"] for _, s in before]))
    positions = np.array([m.pose[:2] for r, m in obs.fresh(0.5).items() if r in fleet.ids])
    pose = farthest_point(fleet.params.region, positions)
    template = obs.fresh(0.5)[fleet.ids[0]]
    est = fleet.params
    with fleet.joined(FAULTY) as bus:
        faulty = FaultyRobot(bus, template, pose, mode)
        faulty.honest_mean = before[-1][1]["a_mean"]
        faulty.start(est.beta, est.a_max)
        during = watch(fleet, obs, tm.fault_s, epoch, faulty)
        faulty.stop()
    after = watch(fleet, obs, tm.after_s, epoch)
    return summary(mode, before, during, after, H_before, pose, faulty.sent, est)


def summary(
    mode: str,
    before: list,
    during: list,
    after: list,
    H_before: float,
    pose: Any,
    sent: int,
    est: Any,
) -> dict[str, Any]:
    ranges = [s for _, s in during + after]
    bad = [t for t, s in after if abs(s["H"] / H_before - 1.0) > 0.05]
    back = 0.0 if not bad else bad[-1] + SAMPLE_S
    recovered = not bad or bad[-1] < after[-1][0]
    lo, hi = min(s["a_min"] for s in ranges), max(s["a_max"] for s in ranges)
    return {
        "mode": mode,
        "faulty_pose": pose,
        "faulty_states_sent": sent,
        "faulty_seen_as_peer": max(s["peers_max"] for _, s in during) == N,
        "H_before": H_before,
        "H_worst_during": max(s["H"] for _, s in during),
        "H_end": after[-1][1]["H"],
        "recovered_after_s": back if recovered else None,
        "rho_bar_before_max_m": max(s["rho_bar"] for _, s in before),
        "rho_bar_max_during_m": max(s["rho_bar"] for _, s in during),
        "a_hat_min": lo,
        "a_hat_max": hi,
        "in_bounds": bool(lo >= est.beta - 1e-12 and hi <= est.a_max + 1e-12),
        "suspected_by_max": max(s["suspecting"] for _, s in during),
        "samples": [len(before), len(during), len(after)],
    }


def measure(quick: bool, workdir: Path) -> dict[str, Any]:
    from adacov.tools.demo.fleet import LAB_M
    from adacov.tools.ops.observer import Observer

    fleet, tm = Fleet(workdir), timing(quick)
    results: dict[str, Any] = {}
    with Observer(fleet.session("observer"), FLEET, LAB_M) as obs:
        try:
            epoch = fleet.start()
            formed = obs.wait_for(
                lambda s: all(r in s and s[r].peers == N - 1 for r in fleet.ids), 120.0
            )
            if formed is None:
                raise RuntimeError(f"fleet did not form: {fleet.procs.log_text(fleet.ids[0])}")
            # converge first: the fault must meet a fleet at rest (the sim bench: 30 s)
            obs.wait_for(lambda s: max(s[r].rho for r in fleet.ids) < 0.02, 20 if quick else 90)
            for mode in MODES:
                results[mode] = run_mode(fleet, obs, mode, tm, epoch)
        finally:
            results["exit_codes"] = fleet.procs.stop_all(timeout_s=5.0)
    return results


def _rows(r: dict[str, Any]) -> list[tuple[str, Any, str, str]]:
    m = r["mode"]
    back = r["recovered_after_s"]
    return [
        (f"faulty {m}: honest a_hat in [beta, a_max]", str(r["in_bounds"]), "", "True"),
        (f"faulty {m}: honest a_hat min", r["a_hat_min"], "", ">= beta"),
        (f"faulty {m}: honest a_hat max", r["a_hat_max"], "", "<= a_max"),
        (f"faulty {m}: honest rho_bar max before", r["rho_bar_before_max_m"], "m", ""),
        (f"faulty {m}: honest rho_bar max, fault on", r["rho_bar_max_during_m"], "m", "< 0.1"),
        (f"faulty {m}: H worst during / before", r["H_worst_during"] / r["H_before"], "", ""),
        (
            f"faulty {m}: H within 5 % after the stop",
            back if back is not None else "never",
            "s",
            "<= 60",
        ),
        (f"faulty {m}: honest robots suspecting it", r["suspected_by_max"], "of 4", ""),
    ]


def run(quick: bool) -> dict[str, Any]:
    import os

    with tempfile.TemporaryDirectory(prefix="adacov-bench-robust-fleet-") as tmp:
        results = measure(quick, Path(tmp))
    rows = [row for mode in MODES for row in _rows(results[mode])]
    rows.append(("machine load average at the end", os.getloadavg()[0], "", ""))
    return {"rows": rows, "json": results}
