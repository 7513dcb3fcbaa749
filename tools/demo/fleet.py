"""A loopback fleet on 127.0.0.1 for the demo, the fleet benchmark and the integration tests.

Writes a fleet file (configs/robots/loopback.yaml with free ports and a time-compressed light),
launches ``adacov router`` and ``adacov daemon`` as child processes (exec, never a bare fork: the
parent holds a zenoh session) and stops them with SIGTERM.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from contextlib import ExitStack
from pathlib import Path
from typing import IO, Any

import yaml

from adacov.runtime.config import CONFIG_DIR, load_yaml
from adacov.runtime.zenoh_config import robot_zid, zid_order

TEMPLATE = CONFIG_DIR / "robots" / "loopback.yaml"
#: parameters of the lab basis (8 x 8)
LAB_M = 64
#: the lab's start poses (section V's corner, 1 m apart: a P3-AT is 0.63 x 0.51 m), then more
#: robots on the same 1 m grid (4 per row, 20 fit the 4.7 x 6.6 m lab)
LAB_POSES = [(0.6, 0.6, 0.0), (1.6, 0.6, 0.0), (0.6, 1.6, 0.0), (1.6, 1.6, 0.0)]


def start_poses(n: int) -> list[tuple[float, float, float]]:
    extra = [(0.6 + 1.0 * (i % 4), 2.6 + 1.0 * (i // 4), 0.0) for i in range(max(0, n - 4))]
    return (LAB_POSES + extra)[:n]


def free_ports(n: int) -> list[int]:
    """n distinct free TCP ports on 127.0.0.1 (all held until every one is chosen)."""
    with ExitStack() as stack:
        ports = []
        for _ in range(n):
            s = stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_STREAM))
            s.bind(("127.0.0.1", 0))
            ports.append(s.getsockname()[1])
        return ports


def port_is_free(port: int) -> bool:
    """Nothing listens on 127.0.0.1:``port`` and we may bind it."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


def endpoint(port: int, secure: bool = False) -> str:
    return f"{'tls' if secure else 'tcp'}/127.0.0.1:{port}"


#: the members of a local fleet's CA besides its robots (the demo's and tests' own sessions)
LOCAL_MEMBERS = (("router", "router"), ("observer", "observer"), ("operator", "operator"))


def make_fleet_ca(folder: Path, fleet: str, robots: Sequence[str]) -> Path:
    """An ephemeral CA in ``folder`` with a certificate for each robot, the router, an observer
    and an operator (the layout of ``adacov certs``); returns the folder."""
    from adacov.runtime.pki import issue, make_ca, write_pair

    ca_key, ca = make_ca(fleet, days=2.0)
    write_pair(folder, "ca", ca_key, ca)
    members = [(r, "robot") for r in robots] + list(LOCAL_MEMBERS)
    for name, role in members:
        write_pair(folder, name, *issue(ca_key, ca, name, role, days=2.0))
    return folder


def fleet_config(
    *,
    n: int,
    ports: Sequence[int],
    seeds: Sequence[str],
    fleet: str = "demo",
    switch_at_s: float | None = 30.0,
    v_max_m_s: float | None = None,
    omega_max_rad_s: float | None = None,
    daemon: dict[str, Any] | None = None,
    security: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The loopback fleet file for ``n`` robots ``loop-1..n`` listening on ``ports``.

    ``seeds``: endpoints every robot connects to (a router, or the observer's session), and each
    robot is linked to the ``RING_SEEDS`` robots on each side of it in a ring (``ring_seeds``,
    one dial per pair), so that losing the router or one robot does not isolate a restarted
    one; gossip meshes the rest. ``security``: the
    ``bus.security`` section (robots then listen on ``tls/``); None writes ``insecure: true``
    (plain TCP). ``switch_at_s`` moves the light's second source earlier (time compression); the
    speed limits, when given, replace both the coverage limits and the loopback base's.
    """
    cfg = load_yaml(TEMPLATE)
    cfg["fleet"] = fleet
    if switch_at_s is not None:
        sources = cfg["truth"]["sources"]
        sources[1]["at"] = float(switch_at_s)
    limits = cfg["coverage"]["limits"]
    if v_max_m_s is not None:
        limits["v_m_s"] = cfg["base"]["v_max_m_s"] = float(v_max_m_s)
    if omega_max_rad_s is not None:
        limits["omega_rad_s"] = cfg["base"]["omega_max_rad_s"] = float(omega_max_rad_s)
    cfg["bus"] = {
        "mode": "peer",
        "connect": list(seeds),
        "lease_ms": 10000,
        "security": security or {"insecure": True},
    }
    cfg["daemon"] = {**cfg.get("daemon", {}), **(daemon or {})}
    listen = [endpoint(p, secure=security is not None) for p in ports[:n]]
    ids = [f"loop-{i + 1}" for i in range(n)]
    # the ids their daemons will run with: each pair is dialled by the greater, as gossip dials
    zids = [robot_zid(fleet, r, (ep,)) for r, ep in zip(ids, listen, strict=True)]
    cfg["robots"] = {
        ids[i]: {
            "base": {"start_pose": list(pose), "seed": i},
            "bus": {"listen": [listen[i]], "connect": [*seeds, *ring_seeds(i, listen, zids=zids)]},
        }
        for i, pose in enumerate(start_poses(n))
    }
    return cfg


#: how far round the ring of a fleet file a robot is linked to others (each pair dialled once)
RING_SEEDS = 3


def ring_seeds(
    i: int, endpoints: Sequence[str], k: int = RING_SEEDS, zids: Sequence[str] | None = None
) -> list[str]:
    """Robot i's seeds among the others: it is linked to the ``k`` robots on each side of it in a
    ring, and each such pair is dialled by one side only. With the robots' zenoh ids (``zids``)
    the greater id dials (``zid_order``), the side gossip makes dial too, so the pair gets one
    link; without them, the side with the shorter way forward (the lower index on a tie). Two
    robots that both dial get a second, idle TCP link that zenoh closes with a blocking 10 s
    SO_LINGER (docs/protocol.md); the dialling side re-dials a closed session by itself."""
    n, reach = len(endpoints), min(k, len(endpoints) - 1)
    near = dict.fromkeys([(i + d) % n for d in range(1, reach + 1)])
    near |= dict.fromkeys([(i - d) % n for d in range(1, reach + 1)])

    def dials(j: int) -> bool:
        if zids is not None:
            return zid_order(zids[i]) > zid_order(zids[j])
        forward = (j - i) % n
        return forward < n - forward or (forward == n - forward and i < j)

    return [endpoints[j] for j in near if dials(j)]


def seeded_fleet(
    directory: Path,
    seed_port: int,
    n: int,
    *,
    fleet: str = "itest",
    secure: bool = False,
    **kwargs: Any,
) -> tuple[Path, list[str]]:
    """Write a fleet file of ``n`` robots that all connect to one seed session on ``seed_port``
    (an observer's or a router's); returns the file and the robot ids. ``secure``: a new CA in
    ``directory/certs`` and mutual TLS (the seed then needs ``observer_bus(..., certs=...)``)."""
    ids = [f"loop-{i + 1}" for i in range(n)]
    security = None
    if secure:
        make_fleet_ca(directory / "certs", fleet, ids)
        security = {"dir": "certs"}
    seed = endpoint(seed_port, secure=secure)
    cfg = fleet_config(
        n=n, ports=free_ports(n), seeds=[seed], fleet=fleet, security=security, **kwargs
    )
    return write_config(directory / f"{fleet}.yaml", cfg), list(cfg["robots"])


def member_security(certs: Path, fleet: str, identity: str, robots: Sequence[str] = ()) -> Any:
    """SecuritySettings of a session presenting ``certs/<identity>.pem`` in a local fleet."""
    from adacov.runtime.bus_security import SecuritySettings

    return SecuritySettings.from_config(
        {"dir": str(certs)}, "bus.security", fleet=fleet, identity=identity, roster=robots
    )


def observer_bus(
    port: int,
    *,
    certs: Path | None = None,
    fleet: str = "itest",
    robots: Sequence[str] = (),
    identity: str = "observer",
) -> Any:
    """A peer session listening on ``port``: the seed every daemon of a local fleet connects to;
    with ``certs`` (a folder of make_fleet_ca) over mutual TLS as ``identity``."""
    from adacov.runtime.zenoh_bus import ZenohBus
    from adacov.runtime.zenoh_config import BusSettings

    security = None if certs is None else member_security(certs, fleet, identity, robots)
    listen = (endpoint(port, secure=security is not None),)
    return ZenohBus(BusSettings(mode="peer", listen=listen, lease_ms=10000, security=security))


def write_config(path: Path, cfg: dict[str, Any]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def adacov_cmd(*args: str) -> list[str]:
    """``adacov ARGS`` with this interpreter (works in any venv, no PATH lookup)."""
    return [sys.executable, "-m", "adacov.tools.cli", *args]


def daemon_cmd(config: Path, robot: str, epoch: float | None = None) -> list[str]:
    cmd = adacov_cmd("daemon", "--config", str(config), "--robot", robot)
    return cmd + (["--epoch", repr(epoch)] if epoch is not None else [])


class Processes:
    """Child processes with their output in log files; ``stop_all`` is SIGTERM, wait, SIGKILL."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: dict[str, IO[bytes]] = {}

    def start(self, name: str, cmd: list[str], env: dict[str, str] | None = None) -> Any:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        # a restart under the same name appends to its log; a first start begins a new one
        mode = "ab" if name in self.procs else "wb"
        if name in self._logs:
            self._logs.pop(name).close()
        log = open(self.log_dir / f"{name}.log", mode)  # noqa: SIM115 - closed in stop_all
        full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        # a new process group: a terminal's Ctrl-C reaches only the parent, which then stops
        # the children in order (SIGTERM) instead of every process racing on its own SIGINT
        proc = subprocess.Popen(
            cmd, stdout=log, stderr=subprocess.STDOUT, env=full_env, start_new_session=True
        )
        self.procs[name], self._logs[name] = proc, log
        return proc

    def log_text(self, name: str) -> str:
        path = self.log_dir / f"{name}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def signal(self, name: str, sig: int) -> None:
        proc = self.procs[name]
        if proc.poll() is None:
            proc.send_signal(sig)

    def wait(self, name: str, timeout_s: float) -> int | None:
        try:
            return self.procs[name].wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def stop_all(self, timeout_s: float = 5.0, names: Sequence[str] | None = None) -> dict:
        """SIGTERM to each (routers last), wait up to ``timeout_s``; returns exit codes."""
        chosen = list(names or self.procs)
        order = sorted(chosen, key=lambda n: n.startswith("router"))
        for name in order:
            self.signal(name, signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        codes = {}
        for name in order:
            code = self.wait(name, max(0.0, deadline - time.monotonic()))
            if code is None:
                # a daemon that did not stop: its threads' stacks into its log first (SIGUSR1,
                # faulthandler), then SIGKILL
                self.signal(name, signal.SIGUSR1)
                self.wait(name, 1.0)
                self.procs[name].kill()
                code = self.procs[name].wait()
            codes[name] = code
            log = self._logs.pop(name, None)
            if log is not None:
                log.close()
        return codes
