"""The netlab bench's fleet: variants of the fleet settings, the 4-robot lab fleet over two
network namespaces and ``run_script``, which runs one timed script of network events on it.

Side ``a`` holds the router and loop-1, loop-2, side ``b`` loop-3, loop-4, side ``tools`` the
recorder; the relay impairs a <-> b only (the recorder's paths stay clean, so it sees what the
robots publish, not what they hear). Needs root (tools/netlab/lab.py).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from adacov.runtime.config import shipped_config
from adacov.runtime.zenoh_config import robot_zid, zid_order
from adacov.tools.demo import fleet as df
from adacov.tools.netlab.lab import NetLab

SIDES = ("a", "b", "tools")
ROBOT_SIDE = {"loop-1": "a", "loop-2": "a", "loop-3": "b", "loop-4": "b"}
ROUTER_PORT, ROBOT_PORT0 = 7447, 7451
FLEET = "netlab"
#: the recorder and router listen this long before the robots come
SETTLE_S = 1.0


@dataclass(frozen=True)
class Variant:
    """Fleet settings under test; ``zenoh`` are json5 keys inserted into robots and router."""

    name: str
    proto: str = "tcp"
    lease_ms: int = 3000
    stale_after_s: float = 1.0
    peer_hold_s: float | None = None  # daemon.peer_hold_s (None: stale_after_s, no hold)
    seeds: str = "router"  # router: the router only; all: the router and every other robot;
    # lower: the router and the robots listed before this one (each pair dialled one way only);
    # zid: the router and the robots with a lower zenoh id (one way, the way gossip dials too)
    zenoh: dict[str, Any] = field(default_factory=dict)  # merged into every session's config
    shipped: bool = False  # start from configs/zenoh/robot.json5 and router.json5
    sysctl: dict[str, str] = field(default_factory=dict)  # set in every namespace
    env: dict[str, str] = field(default_factory=dict)  # of every daemon and the router


#: Linux's thin-stream rule: the first 6 retransmission timeouts of a socket with < 4 packets in
#: flight stay linear (no doubling), which is what a 10 Hz state stream is
THIN = {"net.ipv4.tcp_thin_linear_timeouts": "1"}


def sysctl_file(text: str) -> dict[str, str]:
    """The settings of a sysctl.d file: ``key = value`` lines; comments, blank lines and the
    leading "-" (ignore a failure) left out."""
    out = {}
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith(("#", ";")) and "=" in line:
            key, value = line.split("=", 1)
            out[key.strip().lstrip("-")] = value.strip()
    return out


#: what configs/systemd/90-adacov-tcp.conf sets (thin-stream timeouts, RTO at most 1 s)
SHIPPED_SYSCTL = sysctl_file(shipped_config("90-adacov-tcp.conf").read_text())
#: what configs/ ship since issue 12: robot.json5 and router.json5, lease 10 s, the daemon's
#: stale_after_s 5 s, every robot seeded with the router and the robots of lower zenoh id (each
#: pair dialled once, by the greater id, as gossip dials; until 2026-12-16 "all": each pair
#: dialled both ways), and the sysctl file configs/systemd/90-adacov-tcp.conf ("new" only)
NEW: dict[str, Any] = {
    "shipped": True, "lease_ms": 10000, "stale_after_s": 5.0, "peer_hold_s": 15.0, "seeds": "zid"
}  # fmt: skip
#: each variant's settings over ``Variant``'s defaults, the fleet files as they were before
#: issue 12 (``old``: one seed, TCP, lease 3 s, stale 1 s)
VARIANT_SETTINGS: dict[str, dict[str, Any]] = {
    "old": {},
    "lease10": {"lease_ms": 10000},
    "stale3": {"stale_after_s": 3.0},
    "lease10-stale3": {"lease_ms": 10000, "stale_after_s": 3.0},
    "udp": {"proto": "udp"},
    "udp-stale3": {"proto": "udp", "stale_after_s": 3.0},
    "tls": {"proto": "tls"},
    "quic": {"proto": "quic"},
    "multilink": {"proto": "tcp+udp", "seeds": "all"},
    "multilink4": {
        "proto": "tcp+udp", "seeds": "all", "zenoh": {"transport": {"unicast": {"max_links": 4}}}
    },
    "multilink-lease10": {"proto": "tcp+udp", "seeds": "all", "lease_ms": 10000},
    "thin": {"sysctl": THIN},
    "thin-lease10-stale2": {"sysctl": THIN, "lease_ms": 10000, "stale_after_s": 2.0},
    "lease10-stale5": {"lease_ms": 10000, "stale_after_s": 5.0},
    "thin-lease10-stale5": {"sysctl": THIN, "lease_ms": 10000, "stale_after_s": 5.0},
    "new": {**NEW, "sysctl": SHIPPED_SYSCTL},
    # the shipped config until 2026-12-16: the thin-stream sysctl only (RTO backoff uncapped);
    # the variants below were measured with it and keep it
    "new-thin": {**NEW, "sysctl": THIN},
    "new-tls": {**NEW, "proto": "tls", "sysctl": THIN},
    "new-stale3": {**NEW, "stale_after_s": 3.0},
    # zenoh's receiving runtime with 4 worker threads instead of its one: a link whose close
    # blocks (SO_LINGER on a lossy path) holds up one worker, not every link's reception
    "new-rx4": {**NEW, "sysctl": THIN, "env": {"ZENOH_RUNTIME": "(rx: (worker_threads: 4))"}},
    # each pair of robots dialled one way only: no second, idle link whose lease expires, but
    # gossip still makes the lesser id dial where its configured dialler is the greater
    "new-oneway": {**NEW, "sysctl": THIN, "seeds": "lower"},
    # the fleet files until 2026-12-16: every robot dials the router and every other robot
    "new-all": {**NEW, "sysctl": THIN, "seeds": "all"},
    # the new config with a 20 s lease: a link that TCP's backoff stalls for 10-20 s is not
    # closed (nor the peer's token dropped); a frozen robot's token lasts twice as long
    "new-lease20": {**NEW, "sysctl": THIN, "lease_ms": 20000},
    # the new config without the hold of stale peers (daemon.peer_hold_s = stale_after_s)
    "new-nohold": {**NEW, "sysctl": THIN, "peer_hold_s": 5.0},
}  # fmt: skip
VARIANTS = {name: Variant(name, **kw) for name, kw in VARIANT_SETTINGS.items()}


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
        daemon={"stale_after_s": v.stale_after_s, "peer_hold_s": v.peer_hold_s or v.stale_after_s},
    )
    for robot, over in cfg["robots"].items():
        seeds = router_endpoints(v.proto)
        if v.seeds in ("all", "lower", "zid"):
            others = list(ROBOT_SIDE)
            others = others[: others.index(robot)] if v.seeds == "lower" else others
            if v.seeds == "zid":
                zid = robot_zid(FLEET, robot, tuple(robot_endpoints(robot, v.proto)))
                others = [r for r in others if zid_order(zid) > zid_order(
                    robot_zid(FLEET, r, tuple(robot_endpoints(r, v.proto)))
                )]  # fmt: skip
            seeds += [e for r in others if r != robot for e in robot_endpoints(r, v.proto)]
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
                if not Path("/proc/sys", *key.split(".")).exists():
                    continue  # not in this kernel (tcp_rto_max_ms: Linux < 6.15), as "-" does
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
        self.start("router", "a", cmd, dict(self.v.env))

    def start_robot(self, robot: str, epoch: float, env: dict[str, str] | None = None) -> None:
        env = {**self.v.env, **(env or {})}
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

    def up(self, marks: dict[str, float]) -> None:
        """The namespaces' sysctls, the recorder and router, then every robot (``start``)."""
        self.sysctl()
        self.start_recorder()
        self.start_router()
        time.sleep(SETTLE_S)
        marks["start"] = time.time()
        for robot in ROBOT_SIDE:
            self.start_robot(robot, marks["start"])

    def act(self, action: str, arg: Any, epoch: float, status: StatusListener) -> None:
        """One step of a script (see ``Step``)."""
        if action == "wait":
            time.sleep(arg)
        elif action == "cut":
            self.lab.partition(["a", "tools"], ["b", "tools"])
        elif action == "heal":
            self.lab.heal()
        elif action == "kill":
            for name in arg:
                self.procs.signal(name, signal.SIGKILL)
                self.procs.wait(name, 5.0)
        elif action == "restart":
            self.start_robot(arg, epoch, {"NOTIFY_SOCKET": str(status.path)})
        else:
            raise ValueError(f"unknown step {action!r}")

    def stop(self) -> None:
        names = [n for n in self.procs.procs if n != "recorder"]
        self.procs.stop_all(timeout_s=5.0, names=names)
        self.procs.stop_all(timeout_s=5.0, names=["recorder"])


@dataclass
class Run:
    """What one script left: the recorded states, the coverage parameters, the wall time each
    labelled step began (and ``start``, when the robots were started), the restarted daemon's
    own sd_notify lines and the relay's counts."""

    states: list[tuple[float, Any]]
    params: Any
    marks: dict[str, float]
    status: list[tuple[float, str]]
    relay: dict[str, Any]


#: one step of a script: (label, action, argument); actions: ``wait`` (seconds), ``cut`` (side
#: a from side b, the recorder still sees both), ``heal``, ``kill`` (process names, SIGKILL),
#: ``restart`` (a robot, with a NOTIFY_SOCKET of the bench's to read its STATUS= lines)
Step = tuple[str, str, Any]


def run_script(
    v: Variant,
    steps: Sequence[Step],
    keep: Path | None = None,
    impair: tuple[float, float] = (0.0, 0.0),
) -> Run:
    """Impair a <-> b (loss, delay ms), start the recorder, router and robots, run ``steps``."""
    total_s = sum(arg for _, action, arg in steps if action == "wait")
    marks: dict[str, float] = {}
    with _workdir(keep) as tmp, _lab() as lab, contextlib.ExitStack() as stack:
        if impair != (0.0, 0.0):
            lab.impair(*impair, src="a", dst="b")
            lab.impair(*impair, src="b", dst="a")
        fleet = LabFleet(lab, v, Path(tmp), total_s)
        status = stack.enter_context(StatusListener(Path(tmp) / "notify.sock"))
        try:
            fleet.up(marks)
            for label, action, arg in steps:
                marks[label] = time.time()
                fleet.act(action, arg, marks["start"], status)
        finally:
            fleet.stop()
        relay = lab.status()["counts"]
        return Run(fleet.states(), fleet.params(), marks, list(status.lines), relay)


class StatusListener:
    """A NOTIFY_SOCKET of our own: the sd_notify datagrams of one daemon with their times."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.lines: list[tuple[float, str]] = []
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> StatusListener:
        # a kept work folder holds the socket of the run before (--keep with several runs)
        self.path.unlink(missing_ok=True)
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
