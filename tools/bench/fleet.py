"""``adacov bench fleet``: N loopback daemons as real processes on 127.0.0.1, measured from outside.

Per fleet size:
- period error p99 over every tick of every daemon in the window (each state carries its tick's
  own period), and each daemon's own p99 over its last 100 ticks (the worst daemon's is an
  extreme of 20: one stall of the machine decides it);
- state latency p99: arrival wall time minus the sender's stamp (one machine, one clock), with
  arrivals stamped on zenoh's receiving thread, where a daemon's ring receives them, and also
  by a Python callback thread (one more thread wake-up);
- CPU and RSS per daemon (from /proc), estop latency (command put to the first state showing
  estop with zero velocity) and the SIGTERM-to-exit time;
- how long the machine itself stalls: a process that only sleeps 1 ms at a time (a virtual
  machine's vCPUs pause now and then); no daemon can be on time while that process is late.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from adacov.runtime.loop import percentile

SIZES = (4, 20)
TICKS_PER_S = os.sysconf("SC_CLK_TCK")
PAGE = os.sysconf("SC_PAGE_SIZE")


def cpu_s(pid: int) -> float:
    """utime + stime of a process, seconds (fields 14 and 15 of /proc/PID/stat)."""
    text = Path(f"/proc/{pid}/stat").read_text()
    fields = text.rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS_PER_S


#: the name prefixes of zenoh's runtime threads (``rx-0`` ...); every other thread is Python's
ZENOH_THREADS = frozenset(("rx", "tx", "net", "acc", "app"))


def thread_cpu_s(pid: int) -> dict[str, float]:
    """utime + stime of a process's threads, summed by kind: zenoh's runtime threads are named
    ``rx-0``, ``tx-0``, ``net-0``, ``acc-0``, ``app-0``; Python's all share the process's name."""
    out: dict[str, float] = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            comm = Path(f"/proc/{pid}/task/{tid}/comm").read_text().strip()
            fields = Path(f"/proc/{pid}/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
        except (FileNotFoundError, ProcessLookupError):  # the thread ended meanwhile
            continue
        prefix, _, number = comm.rpartition("-")
        kind = prefix if prefix in ZENOH_THREADS and number.isdigit() else "python"
        out[kind] = out.get(kind, 0.0) + (int(fields[11]) + int(fields[12])) / TICKS_PER_S
    return out


def thread_cpu_pct(
    before: dict[str, dict[str, float]], after: dict[str, dict[str, float]], seconds: float
) -> dict[str, float]:
    """Mean % of a core per process by thread kind between two ``thread_cpu_s`` snapshots."""
    total: dict[str, float] = {}
    for proc, kinds in after.items():
        for kind, cpu in kinds.items():
            total[kind] = total.get(kind, 0.0) + cpu - before[proc].get(kind, 0.0)
    return {k: 100 * v / len(after) / seconds for k, v in sorted(total.items())}


def rss_mb(pid: int) -> float:
    pages = int(Path(f"/proc/{pid}/statm").read_text().split()[1])
    return pages * PAGE / 1e6


#: a process that only sleeps 1 ms at a time for argv[1] seconds and prints how late it woke
_PROBE = """
import json, sys, time
step, end, late = 0.001, time.monotonic() + float(sys.argv[1]), []
last = time.monotonic()
while last < end:
    time.sleep(step)
    now = time.monotonic()
    late.append(1000 * (now - last - step))
    last = now
print(json.dumps(late))
"""


class StallProbe:
    """Runs ``_PROBE`` in its own process (no GIL shared with the observer) over the window."""

    def __init__(self, window_s: float) -> None:
        self.window_s = window_s
        self.late_ms: list[float] = []
        self._proc: subprocess.Popen[str] | None = None

    def __enter__(self) -> StallProbe:
        cmd = [sys.executable, "-c", _PROBE, repr(self.window_s)]
        self._proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
        return self

    def __exit__(self, *exc: object) -> None:
        assert self._proc is not None
        out, _ = self._proc.communicate(timeout=self.window_s + 30)
        self.late_ms = json.loads(out) if self._proc.returncode == 0 and out else []


@dataclass(frozen=True)
class CpuWindow:
    """What ``measure_window`` saw over one window: its span, each process's CPU %, the CPU % by
    thread kind, and how late a sleeping probe process woke (the machine's own stalls)."""

    t0: float
    t1: float
    cpu_pct: dict[str, float]
    by_kind: dict[str, float]
    stall_ms: list[float]


def measure_window(pids: dict[str, int], window_s: float) -> CpuWindow:
    """Sleep ``window_s`` while reading each process's CPU time and the stall probe."""
    with StallProbe(window_s) as probe:
        cpu0, t0 = {r: cpu_s(p) for r, p in pids.items()}, time.monotonic()
        threads0 = {r: thread_cpu_s(p) for r, p in pids.items()}
        time.sleep(window_s)
        cpu1, t1 = {r: cpu_s(p) for r, p in pids.items()}, time.monotonic()
        threads1 = {r: thread_cpu_s(p) for r, p in pids.items()}
    pct = {r: 100 * (cpu1[r] - cpu0[r]) / (t1 - t0) for r in pids}
    by_kind = thread_cpu_pct(threads0, threads1, t1 - t0)
    return CpuWindow(t0, t1, pct, by_kind, list(probe.late_ms))


def pooled_loop_stats(states: list[Any], period_s: float) -> dict[str, float]:
    """Period error and lateness p99 over every tick in ``states`` (one per (robot, seq))."""
    ticks = {(m.robot, m.seq): m.loop for m in states if "period_ms" in m.loop}
    errs = [abs(lp["period_ms"] - 1000 * period_s) for lp in ticks.values() if lp["period_ms"]]
    late = [lp["late_ms"] for lp in ticks.values()]
    lags = [lp["publish_ms"] for lp in ticks.values() if "publish_ms" in lp]
    return {
        "publish_p50_ms": percentile(lags, 50),
        "publish_p99_ms": percentile(lags, 99),
        "period_err_p99_ms": percentile(errs, 99),
        "period_err_max_ms": max(errs, default=float("nan")),
        "late_p99_ms": percentile(late, 99),
        "ticks_pooled": float(len(errs)),
    }


def measure(n: int, window_s: float, workdir: Path, secure: bool = False) -> dict[str, float]:
    """``secure``: the fleet over mutual TLS with the access control (a CA made for the run)."""
    from adacov.runtime.commands import CommandMsg, encode_command
    from adacov.runtime.messages import cmd_key, state_expr
    from adacov.tools.demo.fleet import (
        LAB_M,
        Processes,
        daemon_cmd,
        free_ports,
        observer_bus,
        seeded_fleet,
    )
    from adacov.tools.ops.observer import Observer

    seed = free_ports(1)[0]
    folder, fleet = workdir / f"n{n}{'-tls' if secure else ''}", f"bench{n}"
    config, ids = seeded_fleet(folder, seed, n, fleet=fleet, switch_at_s=None, secure=secure)
    procs = Processes(folder / "logs")
    out: dict[str, float] = {}
    certs = folder / "certs" if secure else None
    bus = observer_bus(seed, certs=certs, fleet=fleet, robots=ids, identity="operator")
    with Observer(bus, fleet, LAB_M) as obs:
        try:
            for r in ids:
                procs.start(r, daemon_cmd(config, r))
            ready = obs.wait_for(
                lambda s: len(s) == n and all(m.peers == n - 1 for m in s.values()), 30.0 + 3.0 * n
            )
            out["startup_ok"] = float(ready is not None)
            # the loops' statistics cover their last 100 ticks: let start-up (20 interpreters
            # importing numpy and zenoh on 2 cores) leave the window first
            time.sleep(11.0)
            pids = {r: procs.procs[r].pid for r in ids}
            # arrival times stamped on zenoh's receiving thread: where a daemon's ring gets them
            arrivals: list[tuple[float, bytes]] = []
            arrival_sub = obs.bus.subscribe(
                state_expr(f"bench{n}"),
                lambda key, payload: arrivals.append((time.time(), payload)),
                network_thread=True,
            )
            cw = measure_window(pids, window_s)
            t0, t1 = cw.t0, cw.t1
            out["machine_stall_p99_ms"] = percentile(cw.stall_ms, 99)
            out["machine_stall_max_ms"] = max(cw.stall_ms, default=float("nan"))
            out["cpu_pct_mean"] = sum(cw.cpu_pct[r] for r in ids) / n
            out["cpu_pct_max"] = max(cw.cpu_pct[r] for r in ids)
            out["rss_mb_max"] = max(rss_mb(p) for p in pids.values())
            out |= {f"cpu_pct_{kind}": pct for kind, pct in cw.by_kind.items()}
            arrival_sub.undeclare()
            window = [(w, m) for t, w, m in obs.since(t0) if t <= t1]
            w0, w1 = window[0][0] if window else 0.0, window[-1][0] if window else 0.0
            latencies = [
                1000 * (w - json.loads(p)["stamp"]) for w, p in list(arrivals) if w0 <= w <= w1
            ]
            out["latency_p50_ms"] = percentile(latencies, 50)
            out["latency_p99_ms"] = percentile(latencies, 99)
            # the same states as seen by a Python callback thread (one more thread wake-up)
            at_thread = [1000 * (w - m.stamp_s) for w, m in window]
            out["latency_callback_thread_p99_ms"] = percentile(at_thread, 99)
            out.update(pooled_loop_stats([m for _, m in window], 0.1))
            last = obs.fresh()
            errs = [m.loop.get("period_err_p99_ms", float("nan")) for m in last.values()]
            out["period_err_p99_ms_max"] = max(errs) if errs else float("nan")
            out["period_err_p99_ms_median"] = percentile(errs, 50)
            out["load_avg_1min"] = os.getloadavg()[0]  # other work on the machine skews timing
            out["rate_hz_min"] = min(m.loop.get("rate_hz", 0.0) for m in last.values())
            out["missed_total"] = sum(m.loop.get("missed", 0.0) for m in last.values())
            out["states_per_s"] = len(window) / (t1 - t0)
            t_cmd = time.monotonic()
            cmd = CommandMsg("estop", None, sender="bench", stamp_s=time.time())
            obs.bus.put(cmd_key(f"bench{n}"), encode_command(f"bench{n}", cmd), kind="cmd")
            stopped = obs.wait_for(
                lambda s: all(m.mode == "estop" and m.velocity == (0.0, 0.0) for m in s.values()),
                5.0,
                max_age_s=0.3,
            )
            first: dict[str, float] = {}
            for t, _, m in obs.since(t_cmd):
                if m.mode == "estop" and m.velocity == (0.0, 0.0):
                    first.setdefault(m.robot, t - t_cmd)
            out["estop_ms_max"] = 1000 * max(first.values()) if stopped and first else float("nan")
        finally:
            out["sigterm_exit_s_max"], failed = _stop_timed(procs, ids)
            out["sigterm_unclean"] = float(len(failed))
            for r, code in failed.items():  # the exit and the end of its log, for the reader
                tail = "\n    ".join(procs.log_text(r).splitlines()[-8:])
                print(f"{r}: exit {code} after SIGTERM; its log ends:\n    {tail}", file=sys.stderr)
    return out


def _stop_timed(procs: Any, ids: list[str]) -> tuple[float, dict[str, int | None]]:
    """SIGTERM to one daemon at a time: the worst time from the signal to a clean exit (inf if
    any exit was not clean), and the daemons that exited otherwise (code; None: not within
    10 s)."""
    worst, failed = 0.0, {}
    for r in ids:
        t0 = time.monotonic()
        procs.signal(r, signal.SIGTERM)
        code = procs.wait(r, 10.0)
        if code != 0:
            failed[r] = code
        worst = max(worst, time.monotonic() - t0 if code == 0 else float("inf"))
    procs.stop_all(timeout_s=1.0)
    return worst, failed


#: the table: (label, key of measure()'s result, unit, target)
ROWS = (
    ("period error p99 (all ticks)", "period_err_p99_ms", "ms", "<= 10"),
    ("period error max (all ticks)", "period_err_max_ms", "ms", ""),
    ("lateness p99 (all ticks)", "late_p99_ms", "ms", ""),
    ("period error p99 (worst daemon's 100 ticks)", "period_err_p99_ms_max", "ms", ""),
    ("period error p99 (median daemon's 100 ticks)", "period_err_p99_ms_median", "ms", ""),
    ("loop rate (slowest daemon)", "rate_hz_min", "Hz", "10"),
    ("state latency p99 (arrival)", "latency_p99_ms", "ms", "<= 5"),
    ("state latency p99 (Python callback thread)", "latency_callback_thread_p99_ms", "ms", ""),
    ("  of it in the sender: stamp to put return p50", "publish_p50_ms", "ms", ""),
    ("  of it in the sender: stamp to put return p99", "publish_p99_ms", "ms", ""),
    ("CPU per daemon (mean)", "cpu_pct_mean", "% core", ""),
    ("  of it: Python threads (the loop's)", "cpu_pct_python", "% core", ""),
    ("  of it: zenoh receive threads", "cpu_pct_rx", "% core", ""),
    ("  of it: zenoh transmit thread", "cpu_pct_tx", "% core", ""),
    ("RSS per daemon (max)", "rss_mb_max", "MB", "<= 120"),
    ("estop to stopped state (worst)", "estop_ms_max", "ms", "<= 200"),
    ("SIGTERM to exit (worst)", "sigterm_exit_s_max", "s", "<= 1"),
    ("daemons not exiting 0 within 10 s of SIGTERM", "sigterm_unclean", "", "0"),
    ("machine load average during the run", "load_avg_1min", "", ""),
    ("stall p99 of a 1 ms sleeper", "machine_stall_p99_ms", "ms", ""),
    ("stall max of a 1 ms sleeper", "machine_stall_max_ms", "ms", ""),
)


#: what ``--security`` compares, plain against TLS
SECURITY_ROWS = (
    ("state latency p99 (arrival)", "latency_p99_ms", "ms", "<= 5"),
    ("state latency p50 (arrival)", "latency_p50_ms", "ms", ""),
    ("CPU per daemon (mean)", "cpu_pct_mean", "% core", ""),
    ("RSS per daemon (max)", "rss_mb_max", "MB", "<= 120"),
    ("period error p99 (all ticks)", "period_err_p99_ms", "ms", "<= 10"),
    ("machine load average during the run", "load_avg_1min", "", ""),
)


def run_security(quick: bool, sizes: tuple[int, ...]) -> dict[str, Any]:
    """Each size over plain TCP, then over mutual TLS with the access control."""
    window_s = 3.0 if quick else 30.0
    rows: list[tuple[str, float, str, str]] = []
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="adacov-bench-tls-") as tmp:
        for n in sizes:
            for secure in (False, True):
                r = measure(n, window_s, Path(tmp), secure=secure)
                kind = "TLS" if secure else "plain"
                results[f"{n}-{kind}"] = r
                rows += [
                    (f"fleet {n} {kind}: {label}", r[k], u, t) for label, k, u, t in SECURITY_ROWS
                ]
    return {"rows": rows, "json": {"window_s": window_s, "fleets": results}}


def run(
    quick: bool, *, security: bool = False, sizes: tuple[int, ...] | None = None
) -> dict[str, Any]:
    if security:
        return run_security(quick, sizes or SIZES)
    window_s = 3.0 if quick else 30.0
    rows: list[tuple[str, float, str, str]] = []
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="adacov-bench-fleet-") as tmp:
        for n in sizes or SIZES:
            r = measure(n, window_s, Path(tmp))
            results[str(n)] = r
            rows += [
                (f"fleet {n}: {label}", r.get(key, float("nan")), unit, target)
                for label, key, unit, target in ROWS
            ]
    return {"rows": rows, "json": {"window_s": window_s, "fleets": results}}


if __name__ == "__main__":
    res = run(quick="--quick" in sys.argv)
    for name, value, unit, target in res["rows"]:
        print(f"{name:48s} {value:10.2f} {unit:7s} {target}")
    print(json.dumps(res["json"], indent=2))
