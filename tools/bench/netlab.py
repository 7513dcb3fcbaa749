"""``adacov bench netlab``: the 4-robot loopback fleet split over two network namespaces.

Side ``a`` holds the router and loop-1, loop-2, side ``b`` loop-3, loop-4, side ``tools`` the
recorder; the relay impairs a <-> b only (the recorder's paths stay clean, so it sees what the
robots publish, not what they hear). Each run records every state and reduces it to a row of
issue 12's table (tools/netlab/measure.py). Variants are fleet settings side by side: the
transport, the lease, ``daemon.stale_after_s`` and the seed endpoints. Needs root; numbers on a
shared 2-core machine are pessimistic.
``python -m adacov.tools.bench.netlab --variant shipped --impair 0.3:50 --duration 60``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from adacov.tools.demo import fleet as df
from adacov.tools.netlab.lab import NetLab

SIDES = ("a", "b", "tools")
ROBOT_SIDE = {"loop-1": "a", "loop-2": "a", "loop-3": "b", "loop-4": "b"}
ROUTER_PORT, ROBOT_PORT0 = 7447, 7451
FLEET = "netlab"


@dataclass(frozen=True)
class Variant:
    """Fleet settings under test; ``zenoh`` are json5 keys inserted into robots and router."""

    name: str
    proto: str = "tcp"
    lease_ms: int = 3000
    stale_after_s: float = 1.0
    seeds: str = "router"  # router: the router only; all: the router and every other robot
    zenoh: dict[str, Any] = field(default_factory=dict)  # merged into every session's config
    shipped: bool = False  # start from configs/zenoh/robot.json5 and router.json5
    sysctl: dict[str, str] = field(default_factory=dict)  # set in every namespace


#: Linux's thin-stream rule: the first 6 retransmission timeouts of a socket with < 4 packets in
#: flight stay linear (no doubling), which is what a 10 Hz state stream is
THIN = {"net.ipv4.tcp_thin_linear_timeouts": "1"}
#: the fleet files as they were before issue 12 (one seed, TCP, lease 3 s, stale 1 s)
OLD = Variant("old")
VARIANTS = {
    "old": OLD,
    "lease10": replace(OLD, name="lease10", lease_ms=10000),
    "stale3": replace(OLD, name="stale3", stale_after_s=3.0),
    "lease10-stale3": replace(OLD, name="lease10-stale3", lease_ms=10000, stale_after_s=3.0),
    "udp": replace(OLD, name="udp", proto="udp"),
    "udp-stale3": replace(OLD, name="udp-stale3", proto="udp", stale_after_s=3.0),
    "tls": replace(OLD, name="tls", proto="tls"),
    "quic": replace(OLD, name="quic", proto="quic"),
    "multilink": replace(OLD, name="multilink", proto="tcp+udp", seeds="all"),
    "multilink4": replace(
        OLD,
        name="multilink4",
        proto="tcp+udp",
        seeds="all",
        zenoh={"transport": {"unicast": {"max_links": 4}}},
    ),
    "multilink-lease10": replace(
        OLD, name="multilink-lease10", proto="tcp+udp", seeds="all", lease_ms=10000
    ),
    "thin": replace(OLD, name="thin", sysctl=THIN),
    "thin-lease10-stale2": replace(
        OLD, name="thin-lease10-stale2", sysctl=THIN, lease_ms=10000, stale_after_s=2.0
    ),
    "lease10-stale5": replace(OLD, name="lease10-stale5", lease_ms=10000, stale_after_s=5.0),
    "thin-lease10-stale5": replace(
        OLD, name="thin-lease10-stale5", sysctl=THIN, lease_ms=10000, stale_after_s=5.0
    ),
    # what configs/ ship since issue 12: robot.json5 and router.json5, lease 10 s, the daemon's
    # stale_after_s 5 s, every robot seeded with the router and the three others, and the
    # thin-stream sysctl of configs/systemd/90-adacov-tcp.conf
    "new": Variant(
        "new", shipped=True, lease_ms=10000, stale_after_s=5.0, seeds="all", sysctl=THIN
    ),
    "new-tls": Variant(
        "new-tls", "tls", shipped=True, lease_ms=10000, stale_after_s=5.0, seeds="all", sysctl=THIN
    ),
    "new-stale3": Variant(
        "new-stale3", shipped=True, lease_ms=10000, stale_after_s=3.0, seeds="all"
    ),
}


def address(side: str) -> str:
    return f"10.99.0.{SIDES.index(side) + 1}"


def endpoints(host: str, port: int, proto: str) -> list[str]:
    """``tcp+udp``: a reliable TCP link and a best-effort UDP link on the same port number."""
    if proto == "tcp+udp":
        return [f"tcp/{host}:{port}?rel=1", f"udp/{host}:{port}?rel=0"]
    return [f"{proto}/{host}:{port}"]


def robot_endpoints(robot: str, proto: str) -> list[str]:
    port = ROBOT_PORT0 + list(ROBOT_SIDE).index(robot)
    return endpoints(address(ROBOT_SIDE[robot]), port, proto)


def router_endpoints(proto: str) -> list[str]:
    return endpoints(address("a"), ROUTER_PORT, proto)


def fleet_file(directory: Path, v: Variant, duration_s: float) -> Path:
    """The lab fleet (demo speeds, the light still for the whole run) with ``v``'s settings."""
    cfg = df.fleet_config(
        n=4,
        ports=[0] * 4,
        seeds=[],
        fleet=FLEET,
        switch_at_s=10 * duration_s + 1000,
        v_max_m_s=0.8,
        omega_max_rad_s=2.5,
        daemon={"stale_after_s": v.stale_after_s},
    )
    for robot, over in cfg["robots"].items():
        seeds = router_endpoints(v.proto)
        if v.seeds == "all":
            seeds += [e for r in ROBOT_SIDE if r != robot for e in robot_endpoints(r, v.proto)]
        over["bus"] = {"listen": robot_endpoints(robot, v.proto), "connect": seeds}
    zfile = zenoh_file(directory, v, "robot")
    # a transport bench: TLS, when the variant has it, comes from its zenoh file, no ACL
    cfg["bus"] = {
        "mode": "peer",
        "lease_ms": v.lease_ms,
        "zenoh_config": str(zfile),
        "security": {"insecure": True},
    }
    return df.write_config(directory / "fleet.yaml", cfg)


def merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, x in over.items():
        out[k] = merge(out[k], x) if isinstance(x, dict) and isinstance(out.get(k), dict) else x
    return out


def zenoh_file(directory: Path, v: Variant, role: str) -> Path:
    """The zenoh config of ``role`` (robot, router, tool) for variant ``v``, as a JSON file."""
    from adacov.runtime.config import CONFIG_DIR

    base: dict[str, Any] = {"scouting": {"multicast": {"enabled": False}}}
    if v.shipped:
        name = "router.json5" if role == "router" else "robot.json5"
        base = _json5(CONFIG_DIR / "zenoh" / name)
    cfg = merge(base, {"transport": {"link": {"tx": {"lease": v.lease_ms}}}})
    if v.proto == "tcp+udp":  # one link of each kind per peer; zenoh picks by reliability
        cfg = merge(cfg, {"transport": {"unicast": {"max_links": 2}}})
    cfg = merge(cfg, v.zenoh)
    if v.proto in ("tls", "quic"):
        from adacov.tools.netlab.tlsfiles import tls_section  # needs cryptography

        cfg = merge(cfg, tls_section(directory))
    path = directory / f"zenoh-{role}.json5"
    path.write_text(json.dumps(cfg, indent=1))
    return path


def _json5(path: Path) -> dict[str, Any]:
    """The shipped json5 as a dict (through zenoh, which parses json5)."""
    import zenoh

    cfg = zenoh.Config.from_file(str(path))
    return {k: json.loads(cfg.get_json(k)) for k in ("mode", "scouting", "transport")}


class LabFleet:
    """The lab, its processes and the recording of one run."""

    def __init__(self, lab: NetLab, v: Variant, tmp: Path, duration_s: float) -> None:
        self.lab, self.v, self.tmp = lab, v, tmp
        self.config = fleet_file(tmp, v, duration_s)
        self.procs = df.Processes(tmp / "logs")
        self.mcap = tmp / "run.mcap"

    def sysctl(self) -> None:
        for side in SIDES:
            for key, value in self.v.sysctl.items():
                cmd = [*self.lab.prefix(side), "sysctl", "-q", "-w", f"{key}={value}"]
                subprocess.run(cmd, check=True)

    def start(
        self, name: str, side: str, cmd: list[str], env: dict[str, str] | None = None
    ) -> None:
        self.procs.start(name, self.lab.prefix(side) + cmd, env=env)

    def start_router(self) -> None:
        cmd = df.adacov_cmd("router")
        cmd += [a for e in router_endpoints(self.v.proto) for a in ("--listen", e)]
        cmd += ["--zenoh-config", str(zenoh_file(self.tmp, self.v, "router"))]
        self.start("router", "a", cmd)

    def start_robot(self, robot: str, epoch: float, env: dict[str, str] | None = None) -> None:
        self.start(robot, ROBOT_SIDE[robot], df.daemon_cmd(self.config, robot, epoch), env)

    def start_recorder(self) -> None:
        seeds = router_endpoints(self.v.proto)
        seeds += [e for r in ROBOT_SIDE for e in robot_endpoints(r, self.v.proto)]
        cmd = df.adacov_cmd("record", "--out", str(self.mcap), "--config", str(self.config))
        cmd += ["--zenoh-config", str(zenoh_file(self.tmp, self.v, "tool"))]
        cmd += [a for s in seeds for a in ("--connect", s)]
        self.start("recorder", "tools", cmd)

    def states(self) -> list[tuple[float, Any]]:
        from adacov.tools.record.mcap_io import read_mcap, recorded_states

        return recorded_states(read_mcap(self.mcap))

    def params(self) -> Any:
        from adacov.runtime.config import load_yaml
        from adacov.runtime.coverage_config import parse_coverage

        return parse_coverage(load_yaml(self.config)["coverage"], path="coverage")

    def stop(self) -> None:
        names = [n for n in self.procs.procs if n != "recorder"]
        self.procs.stop_all(timeout_s=5.0, names=names)
        self.procs.stop_all(timeout_s=5.0, names=["recorder"])


def converge(
    v: Variant, loss: float, delay_ms: float, duration_s: float, keep: Path | None = None
) -> dict[str, Any]:
    """Impair a <-> b, start everything, run ``duration_s``; the table row over the run."""
    from adacov.tools.netlab.measure import table_row

    with _workdir(keep) as tmp, _lab() as lab:
        lab.impair(loss, delay_ms, src="a", dst="b")
        lab.impair(loss, delay_ms, src="b", dst="a")
        fleet = LabFleet(lab, v, Path(tmp), duration_s)
        fleet.sysctl()
        try:
            fleet.start_recorder()
            fleet.start_router()
            time.sleep(1.0)  # the recorder and router listen before the robots come
            t0 = time.time()
            for robot in ROBOT_SIDE:
                fleet.start_robot(robot, t0)
            time.sleep(duration_s)
            t1 = time.time()
        finally:
            fleet.stop()
        row = table_row(fleet.states(), list(ROBOT_SIDE), fleet.params(), t0, t1)
        row["relay"] = lab.status()["counts"]
    return {"variant": v.name, "loss": loss, "delay_ms": delay_ms, "duration_s": duration_s, **row}


def partition(
    v: Variant, before_s: float, cut_s: float, after_s: float, keep: Path | None
) -> dict[str, Any]:
    """Converge for ``before_s``, cut a from b for ``cut_s``, heal, watch ``after_s``: the times
    each side took to see only its own and to settle, then the whole fleet after the heal."""
    from adacov.tools.netlab.measure import table_row

    with _workdir(keep) as tmp, _lab() as lab:
        fleet = LabFleet(lab, v, Path(tmp), before_s + cut_s + after_s)
        fleet.sysctl()
        try:
            fleet.start_recorder()
            fleet.start_router()
            time.sleep(1.0)
            t0 = time.time()
            for robot in ROBOT_SIDE:
                fleet.start_robot(robot, t0)
            time.sleep(before_s)
            t_cut = time.time()
            lab.partition(["a", "tools"], ["b", "tools"])
            time.sleep(cut_s)
            t_heal = time.time()
            lab.heal()
            time.sleep(after_s)
            t_end = time.time()
        finally:
            fleet.stop()
        states, params = fleet.states(), fleet.params()
    sides = {s: [r for r, x in ROBOT_SIDE.items() if x == s] for s in ("a", "b")}
    out: dict[str, Any] = {"variant": v.name, "before_s": before_s, "cut_s": cut_s}
    out["before"] = table_row(states, list(ROBOT_SIDE), params, t0, t_cut)
    for side, robots in sides.items():
        out[f"cut_{side}"] = table_row(states, robots, params, t_cut, t_heal)
    out["after"] = table_row(states, list(ROBOT_SIDE), params, t_heal, t_end)
    return out


def router_killed(
    v: Variant, before_s: float, down_s: float, after_s: float, keep: Path | None
) -> dict[str, Any]:
    """Converge, SIGKILL the router and loop-4, restart loop-4 ``down_s`` later (the router
    stays dead): does it find its peers, and does it drive before it does?"""
    with _workdir(keep) as tmp, _lab() as lab:
        fleet = LabFleet(lab, v, Path(tmp), before_s + after_s)
        fleet.sysctl()
        try:
            fleet.start_recorder()
            fleet.start_router()
            time.sleep(1.0)
            t0 = time.time()
            for robot in ROBOT_SIDE:
                fleet.start_robot(robot, t0)
            time.sleep(before_s)
            for name in ("router", "loop-4"):
                fleet.procs.signal(name, signal.SIGKILL)
                fleet.procs.wait(name, 5.0)
            time.sleep(down_s)
            with StatusListener(Path(tmp) / "notify.sock") as status:
                t_restart = time.time()
                fleet.start_robot("loop-4", t0, {"NOTIFY_SOCKET": str(status.path)})
                time.sleep(after_s)
        finally:
            fleet.stop()
        states = fleet.states()
    mine = [(t, m) for t, m in states if m.robot == "loop-4" and t >= t_restart]
    # what the restarted daemon itself reports to systemd (STATUS=...), not what a recorder,
    # itself reconnecting, happens to hear
    found = next((t - t_restart for t, text in status.lines if ", 3 peers" in text), None)
    first = next((t - t_restart for t, text in status.lines if "READY=1" in text), None)
    return {
        "variant": v.name,
        "down_s": down_s,
        "restart_ready_after_s": first,
        "restart_sees_3_after_s": found,
        "restart_status": [text for _, text in status.lines][-1:],
        "restart_max_speed_m_s": max((abs(m.velocity[0]) for _, m in mine), default=0.0),
        "others_keep_3": all(
            m.peers >= 2 for t, m in states if m.robot != "loop-4" and t >= t_restart + 5
        ),
    }


def isolated_restart(v: Variant, before_s: float, alone_s: float, after_s: float) -> dict[str, Any]:
    """Converge, kill loop-3 and loop-4, cut b off, restart loop-4 alone there for ``alone_s``
    (it never sees a peer: the quorum must hold it), heal, watch ``after_s``."""
    with _workdir(None) as tmp, _lab() as lab:
        fleet = LabFleet(lab, v, Path(tmp), before_s + alone_s + after_s)
        fleet.sysctl()
        try:
            fleet.start_recorder()
            fleet.start_router()
            time.sleep(1.0)
            t0 = time.time()
            for robot in ROBOT_SIDE:
                fleet.start_robot(robot, t0)
            time.sleep(before_s)
            for name in ("loop-3", "loop-4"):
                fleet.procs.signal(name, signal.SIGKILL)
                fleet.procs.wait(name, 5.0)
            lab.partition(["a", "tools"], ["b", "tools"])
            with StatusListener(Path(tmp) / "notify.sock") as status:
                t_restart = time.time()
                fleet.start_robot("loop-4", t0, {"NOTIFY_SOCKET": str(status.path)})
                time.sleep(alone_s)
                t_heal = time.time()
                lab.heal()
                time.sleep(after_s)
        finally:
            fleet.stop()
        states = fleet.states()
    mine = [(t, m) for t, m in states if m.robot == "loop-4" and t >= t_restart]
    alone = [m for t, m in mine if t < t_heal]
    start_pose = alone[0].pose if alone else None
    moved = max((_dist(m.pose, start_pose) for m in alone), default=0.0) if start_pose else 0.0
    return {
        "variant": v.name,
        "alone_states": len(alone),
        "alone_max_speed_m_s": max((abs(m.velocity[0]) for m in alone), default=0.0),
        "alone_moved_m": moved,
        "alone_status": sorted({text for t, text in status.lines if t < t_heal}),
        # loop-3 stays dead: the two of side a are all there is to see
        "after_heal_sees_2_s": next(
            (t - t_heal for t, text in status.lines if t >= t_heal and ", 2 peers" in text), None
        ),
        "after_heal_first_motion_s": next(
            (t - t_heal for t, m in mine if t >= t_heal and abs(m.velocity[0]) > 0.01), None
        ),
    }


def _dist(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    return float(((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2) ** 0.5)


class StatusListener:
    """A NOTIFY_SOCKET of our own: the sd_notify datagrams of one daemon with their times."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.lines: list[tuple[float, str]] = []
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> StatusListener:
        self._sock.bind(str(self.path))
        self._sock.settimeout(0.2)
        self._thread.start()
        return self

    def _run(self) -> None:
        while self._sock.fileno() >= 0:
            try:
                data = self._sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            self.lines.append((time.time(), data.decode(errors="replace")))

    def __exit__(self, *exc: object) -> None:
        self._sock.close()
        self._thread.join(1.0)


@contextlib.contextmanager
def _workdir(keep: Path | None) -> Iterator[str]:
    if keep is not None:
        keep.mkdir(parents=True, exist_ok=True)
        yield str(keep)
        return
    with tempfile.TemporaryDirectory(prefix="adacov-netlab-") as tmp:
        yield tmp


def _lab() -> NetLab:
    return NetLab(f"nlb{os.getpid() % 100000}", list(SIDES), seed=12)


def format_row(r: dict[str, Any]) -> str:
    def s(x: float | None, f: str = ".1f") -> str:
        return "never" if x is None else format(x, f)

    changes = r["peer_changes"].values()
    return (
        f"{r['variant']:15s} {r['loss']:4.0%} {r['delay_ms']:4.0f} ms | all see 3: "
        f"{s(r['all_peers_s'])} s | rho<0.01 from {s(r['rho_settled_s'])} s | end "
        f"{s(r['end_rho_bar_m'], '.4f')} / {s(r['end_H'], '.1f')} | changes "
        f"{min(changes)}-{max(changes)} ({r['changes_per_min']:.1f}/min max) | short "
        f"{max(r['short_fraction'].values()):.0%}"
    )


#: ``adacov bench netlab``: the configuration before and after issue 12 under its impairments
BENCH_IMPAIRMENTS = ((0.0, 0.0), (0.3, 0.0), (0.3, 50.0))


def run(quick: bool) -> dict[str, Any]:
    """Rows of the issue's table for ``old`` and ``new`` (60 s runs; 20 s with ``quick``)."""
    from adacov.tools.netlab.lab import unavailable

    why = unavailable()
    if why is not None:
        raise ImportError(f"netlab: {why}")  # the bench prints the section as unavailable
    duration = 20.0 if quick else 60.0
    rows: list[tuple[str, Any, str, str]] = []
    results = []
    for name in ("old", "new"):
        for loss, delay in BENCH_IMPAIRMENTS:
            r = converge(VARIANTS[name], loss, delay, duration)
            results.append(r)
            label = f"{name}, {loss:.0%} loss, {delay:g} ms"
            rows += [
                (f"{label}: all see 3 peers after", _num(r["all_peers_s"]), "s", ""),
                (f"{label}: rho_bar < 0.01 from", _num(r["rho_settled_s"]), "s", ""),
                (f"{label}: end rho_bar", _num(r["end_rho_bar_m"]), "m", "<= 0.01"),
                (f"{label}: end H", _num(r["end_H"]), "", "within 1 % of 0 % loss"),
                (f"{label}: peer-count changes (max)", r["changes_per_min"], "/min", "<= 1"),
            ]
    return {"rows": rows, "json": {"duration_s": duration, "runs": results}}


def _num(x: float | None) -> float:
    return float("nan") if x is None else float(x)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m adacov.tools.bench.netlab")
    p.add_argument("--variant", action="append", choices=sorted(VARIANTS))
    p.add_argument("--impair", action="append", help="LOSS:DELAY_MS, e.g. 0.3:50 (repeatable)")
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--json", help="append the rows (JSON lines) to this file")
    p.add_argument("--keep", type=Path, help="keep the fleet file, logs and recording here")
    p.add_argument("--partition", nargs=3, type=float, metavar=("BEFORE", "CUT", "AFTER"))
    p.add_argument("--router-killed", nargs=3, type=float, metavar=("BEFORE", "DOWN", "AFTER"))
    p.add_argument("--isolated", nargs=3, type=float, metavar=("BEFORE", "ALONE", "AFTER"))
    args = p.parse_args(argv)
    if args.isolated:
        for name in args.variant or ["old"]:
            res = isolated_restart(VARIANTS[name], *args.isolated)
            print(json.dumps(res), flush=True)
            _append(args.json, res)
        return 0
    if args.router_killed:
        for name in args.variant or ["old"]:
            res = router_killed(VARIANTS[name], *args.router_killed, args.keep)
            print(json.dumps(res), flush=True)
            _append(args.json, res)
        return 0
    if args.partition:
        for name in args.variant or ["old"]:
            res = partition(VARIANTS[name], *args.partition, args.keep)
            for part in ("before", "cut_a", "cut_b", "after"):
                print(
                    f"{name} {part}: "
                    + format_row({"variant": name, "loss": 0.0, "delay_ms": 0.0, **res[part]}),
                    flush=True,
                )
            _append(args.json, res)
        return 0
    for name in args.variant or ["old"]:
        for spec in args.impair or ["0:0", "0.3:0", "0.3:50"]:
            loss, _, delay = spec.partition(":")
            row = converge(VARIANTS[name], float(loss), float(delay or 0), args.duration, args.keep)
            print(format_row(row), flush=True)
            _append(args.json, row)
    return 0


def _append(path: str | None, row: dict[str, Any]) -> None:
    if path:
        with open(path, "a") as f:
            f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))
    sys.exit(main())
