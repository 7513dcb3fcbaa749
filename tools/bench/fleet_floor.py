"""``adacov bench fleet-floor``: the state latency of a fleet that does nothing but talk.

N processes on the daemons' own fleet file (the same endpoints, ring of links, lease, phases and
zenoh runtime), each with a liveliness token, the daemon's deferred subscription to the fleet's
states (peers' keys pinned, drained once per period, nothing decoded) and one state of the
daemons' size published per period (a fixed message with a new seq and stamp, encoded and put).
No drivers, no coverage tick, no validation: the latency measured here, exactly as ``bench
fleet`` measures it, is the floor that zenoh, the processes and the machine set, and what a
daemon's control work adds to it is all that cutting CPU can win back.

``python -m adacov.tools.bench.fleet_floor CONFIG ROBOT`` is one such process (SIGTERM stops it).
"""

from __future__ import annotations

import dataclasses
import os
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from adacov.runtime.signals import StopSignals
from adacov.tools.bench.fleet import measure_window, rss_mb


def talker(config: str, robot: str) -> int:
    """One floor process: publish at the configured phase, drain, until SIGTERM."""
    from adacov.runtime.daemon import ZENOH_RUNTIME
    from adacov.runtime.daemon_config import load_daemon_config
    from adacov.runtime.loop import Scheduler
    from adacov.runtime.messages import alive_expr, alive_key, encode_state, state_key
    from adacov.runtime.zenoh_bus import ZenohBus

    sys.setswitchinterval(0.0005)  # as the daemon
    os.environ.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)
    cfg = load_daemon_config(config, robot)
    stop = threading.Event()
    StopSignals(lambda _: stop.set(), (signal.SIGTERM,)).install()  # runtime/signals.py
    bus = ZenohBus(cfg.bus)
    bus.open()
    latest = _subscribe(bus, cfg.fleet)
    bus.declare_token(alive_key(cfg.fleet, robot))
    bus.watch_liveliness(
        alive_expr(cfg.fleet), lambda key, alive: _pin(latest, cfg.fleet, key, alive, robot)
    )
    template, key = _template(cfg), state_key(cfg.fleet, robot)
    sched = Scheduler(cfg.params.dt, sleep=stop.wait)
    phase = cfg.options.phase_ms
    sched.start(phase_s=None if phase is None else phase / 1000.0)
    while not stop.is_set():
        tick = sched.wait()
        pinned = len(latest.slots.pinned)
        bus.dispatch()  # the held payloads are handed over and dropped: no decoding
        msg = dataclasses.replace(template, seq=tick.index + 1, peers=pinned, stamp_s=time.time())
        bus.put(key, encode_state(cfg.fleet, msg))
    bus.close()
    return 0


def _subscribe(bus: Any, fleet: str) -> Any:
    """The daemon's deferred subscription to the fleet's states, with a callback that drops."""
    from adacov.runtime.messages import state_expr

    return bus.subscribe_latest(state_expr(fleet), lambda *_: None, clock=time.monotonic)


def _pin(latest: Any, fleet: str, key: str, alive: bool, robot: str) -> None:
    """A live peer's key gets its own slot, as the daemon's Robot pins it."""
    from adacov.runtime.messages import robot_of, state_key

    peer = robot_of(key)
    if peer != robot:
        (latest.slots.pin if alive else latest.slots.unpin)(state_key(fleet, peer))


def _template(cfg: Any) -> Any:
    """A state of the daemons' size: m estimates, a few neighbours, the loop statistics."""
    from adacov.runtime.loop import Scheduler
    from adacov.runtime.messages import StateMsg

    x0, y0, x1, y1 = cfg.params.region.bounds
    m = cfg.params.basis.m
    middle = ((x0 + x1) / 2, (y0 + y1) / 2)
    return StateMsg(
        robot=cfg.robot_id, seq=0, stamp_s=0.0, pose=(*middle, 0.1234567891),
        velocity=(0.1234567891, -0.0234567891),
        a_hat=tuple(0.1 + 1.2345678912345 * k / m for k in range(m)),
        centroid=middle, rho=0.0123456789, alpha=0.123456789, theta=0.0987654321,
        mode="running", neighbours=("loop-1", "loop-2", "loop-3", "loop-4"),
        fingerprint=cfg.params.fingerprint(), loop=Scheduler().stats(), battery_v=13.1,
        phi_meas=1.234567,
    )  # fmt: skip


def measure(n: int, window_s: float, workdir: Path) -> dict[str, float]:
    """``n`` floor processes on a fleet file like ``bench fleet``'s, measured the same way."""
    from adacov.runtime.loop import percentile
    from adacov.runtime.messages import state_expr
    from adacov.tools.demo.fleet import LAB_M, Processes, free_ports, observer_bus, seeded_fleet
    from adacov.tools.ops.observer import Observer

    seed = free_ports(1)[0]
    fleet = f"floor{n}"
    config, ids = seeded_fleet(workdir / f"floor{n}", seed, n, fleet=fleet, switch_at_s=None)
    procs = Processes(workdir / f"floor{n}" / "logs")
    out: dict[str, float] = {}
    with Observer(observer_bus(seed, fleet=fleet), fleet, LAB_M) as obs:
        try:
            for r in ids:
                procs.start(r, [sys.executable, "-m", __name__, str(config), r])
            meshed = obs.wait_for(
                lambda s: len(s) == n and all(m.peers == n - 1 for m in s.values()), 30.0 + 3.0 * n
            )
            out["startup_ok"] = float(meshed is not None)
            time.sleep(5.0)
            out |= _window(obs, ids, procs, window_s, state_expr(fleet), percentile)
        finally:
            procs.stop_all(timeout_s=2.0)
    return out


def _window(
    obs: Any, ids: list[str], procs: Any, window_s: float, expr: str, percentile: Any
) -> dict[str, float]:
    import json

    pids = {r: procs.procs[r].pid for r in ids}
    arrivals: list[tuple[float, bytes]] = []
    sub = obs.bus.subscribe(
        expr, lambda k, p: arrivals.append((time.time(), p)), network_thread=True
    )
    cw = measure_window(pids, window_s)
    t0, t1 = cw.t0, cw.t1
    sub.undeclare()
    latencies = [1000 * (w - json.loads(p)["stamp"]) for w, p in list(arrivals)]
    return {
        **{f"cpu_pct_{kind}": pct for kind, pct in cw.by_kind.items()},
        "latency_p50_ms": percentile(latencies, 50),
        "latency_p99_ms": percentile(latencies, 99),
        "states_per_s": len(latencies) / (t1 - t0),
        "cpu_pct_mean": sum(cw.cpu_pct[r] for r in ids) / len(ids),
        "rss_mb_max": max(rss_mb(p) for p in pids.values()),
        "load_avg_1min": os.getloadavg()[0],
        "machine_stall_p99_ms": percentile(cw.stall_ms, 99),
        "machine_stall_max_ms": max(cw.stall_ms, default=float("nan")),
    }


ROWS = (
    ("state latency p50 (arrival)", "latency_p50_ms", "ms", ""),
    ("state latency p99 (arrival)", "latency_p99_ms", "ms", "<= 5"),
    ("states received per second", "states_per_s", "1/s", ""),
    ("CPU per process (mean)", "cpu_pct_mean", "% core", ""),
    ("  of it: Python threads", "cpu_pct_python", "% core", ""),
    ("  of it: zenoh receive threads", "cpu_pct_rx", "% core", ""),
    ("  of it: zenoh transmit thread", "cpu_pct_tx", "% core", ""),
    ("RSS per process (max)", "rss_mb_max", "MB", ""),
    ("machine load average during the run", "load_avg_1min", "", ""),
    ("stall p99 of a 1 ms sleeper", "machine_stall_p99_ms", "ms", ""),
    ("stall max of a 1 ms sleeper", "machine_stall_max_ms", "ms", ""),
)


def run(quick: bool, *, sizes: tuple[int, ...] | None = None) -> dict[str, Any]:
    window_s = 3.0 if quick else 30.0
    rows: list[tuple[str, float, str, str]] = []
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="adacov-bench-floor-") as tmp:
        for n in sizes or (20,):
            r = results[str(n)] = measure(n, window_s, Path(tmp))
            rows += [
                (f"floor {n}: {label}", r.get(k, float("nan")), unit, t)
                for label, k, unit, t in ROWS
            ]
    return {"rows": rows, "json": {"window_s": window_s, "fleets": results}}


if __name__ == "__main__":
    sys.exit(talker(sys.argv[1], sys.argv[2]))
