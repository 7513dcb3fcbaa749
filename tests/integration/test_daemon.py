"""One daemon process at a time: config errors (exit 2, no port touched), hardware missing (exit 3),
sd_notify READY/WATCHDOG/STATUS/STOPPING on a fake socket, SIGTERM -> base stopped and exit 0."""

from __future__ import annotations

import datetime as dt
import signal
import socket
import subprocess
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from adacov.runtime.config import CONFIG_DIR, load_yaml
from adacov.runtime.pki import issue, load_cert, load_key, write_pair
from adacov.tools.demo.fleet import Processes, adacov_cmd, daemon_cmd, free_ports, make_fleet_ca
from adacov.tools.ops.observer import Observer, poll

pytestmark = pytest.mark.integration


@pytest.fixture
def listener() -> Iterator[socket.socket]:
    """A TCP port standing in for the robot's serial link: it records any connection."""
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    srv.settimeout(0.0)
    yield srv
    srv.close()


def lab_config(tmp_path: Path, port_url: str, **changes: dict) -> Path:
    """p3at-1.yaml on ``port_url`` with a fresh fleet CA in tmp_path/certs (its bus.security)."""
    data = load_yaml(CONFIG_DIR / "robots" / "p3at-1.yaml")
    data["base"]["port"] = port_url
    if not (tmp_path / "certs" / "ca.pem").exists():
        make_fleet_ca(tmp_path / "certs", "lab", ["p3at-1"])
    data["bus"]["security"]["dir"] = str(tmp_path / "certs")
    for key, value in changes.items():
        data[key] = {**data.get(key, {}), **value}
    path = tmp_path / "p3at.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def accepted(srv: socket.socket) -> bool:
    try:
        conn, _ = srv.accept()
    except BlockingIOError:
        return False
    conn.close()
    return True


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"base": {"baudrat": 9600}}, "base.baudrat: unknown option (did you mean 'baudrate'?)"),
        ({"daemon": {"autostrat": True}}, "daemon.autostrat: unknown option"),
        ({"coverage": {"dt": -0.1}}, "coverage.dt"),
    ],
)
def test_config_error_exits_2_before_any_port_is_opened(
    tmp_path: Path, listener: socket.socket, changes: dict, message: str
) -> None:
    url = f"socket://127.0.0.1:{listener.getsockname()[1]}"
    cfg = lab_config(tmp_path, url, **changes)
    proc = subprocess.run(
        adacov_cmd("daemon", "--config", str(cfg)), capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2, proc.stderr
    assert f"config error: {message}" in proc.stderr
    assert not accepted(listener)  # the "serial port" was never touched


def test_unusable_certificate_exits_3_naming_the_file_before_any_port(
    tmp_path: Path, listener: socket.socket
) -> None:
    """Expired, signed by another CA, an operator's, key missing: each named, the serial port
    never opened."""
    url = f"socket://127.0.0.1:{listener.getsockname()[1]}"
    cfg = lab_config(tmp_path, url)
    certs = tmp_path / "certs"
    ca_key, ca = load_key(certs / "ca.key"), load_cert(certs / "ca.pem")
    past = dt.datetime.now(dt.UTC) - dt.timedelta(days=30)
    expired = issue(ca_key, ca, "p3at-1", "robot", days=1.0, now=past)
    make_fleet_ca(tmp_path / "other", "lab", ["p3at-1"])
    foreign = load_key(tmp_path / "other" / "p3at-1.key"), load_cert(tmp_path / "other/p3at-1.pem")
    operator = issue(ca_key, ca, "p3at-1", "operator")  # right CA and CN, wrong role
    cases = [
        (expired, "expired on"),
        (foreign, "not signed by the CA"),
        (operator, "a certificate of role 'operator', this needs robot"),
    ]
    for pair, why in cases:
        write_pair(certs, "p3at-1", *pair)
        proc = subprocess.run(adacov_cmd("daemon", "--config", str(cfg)), **RUN)
        assert proc.returncode == 3, proc.stderr
        assert f"certificate unusable: {certs / 'p3at-1.pem'}: {why}" in proc.stderr
    write_pair(certs, "p3at-1", *issue(ca_key, ca, "p3at-1", "robot"))
    (certs / "p3at-1.key").unlink()
    proc = subprocess.run(adacov_cmd("daemon", "--config", str(cfg)), **RUN)
    assert proc.returncode == 3
    assert f"{certs / 'p3at-1.key'}: private key file missing" in proc.stderr
    assert not accepted(listener)


RUN: dict[str, Any] = {"capture_output": True, "text": True, "timeout": 60}


def test_missing_hardware_exits_3(tmp_path: Path) -> None:
    dead = free_ports(1)[0]  # nothing listens there
    cfg = lab_config(
        tmp_path,
        f"socket://127.0.0.1:{dead}",
        base={"connect_timeout_s": 1.0, "reconnect": False},
    )
    proc = subprocess.run(
        adacov_cmd("daemon", "--config", str(cfg)), capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 3, proc.stderr
    assert "hardware unavailable" in proc.stderr


@pytest.fixture
def notify_socket() -> Iterator[tuple[str, socket.socket]]:
    name = f"adacov-itest-{uuid.uuid4().hex}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(b"\0" + name.encode())
    yield "@" + name, sock
    sock.close()


def test_notify_ready_watchdog_status_and_sigterm(
    tmp_path: Path,
    procs: Processes,
    observer: Observer,
    fleet_file: Any,
    notify_socket: tuple[str, socket.socket],
) -> None:
    address, sock = notify_socket
    config, ids = fleet_file(1)
    env = {"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "400000"}  # ping every 0.2 s
    procs.start(ids[0], daemon_cmd(config, ids[0]), env=env)
    sock.settimeout(30.0)
    first = sock.recv(4096).decode().split("\n")
    t_ready = time.monotonic()
    assert first[0] == "READY=1"
    assert any(line.startswith("STATUS=running, 0 peers") for line in first)
    pings, stopping = [], []
    sock.settimeout(0.05)
    # ten pings from the running loop (one per 0.2 s; how punctual is `adacov bench fleet`'s
    # to say, not a test's): waited for with a generous cap
    while len(pings) < 10 and time.monotonic() - t_ready < 60.0:
        try:
            lines = sock.recv(4096).decode().split("\n")
        except TimeoutError:
            continue
        if "WATCHDOG=1" in lines:
            pings.append(time.monotonic())
    assert len(pings) == 10, pings
    # the daemon is publishing: its state is visible to the observer
    assert observer.wait_for(lambda s: ids[0] in s, 10.0) is not None
    # four zenoh receive workers (runtime.daemon.ZENOH_RUNTIME), not zenoh's default two
    pid = procs.procs[ids[0]].pid
    names = {(t / "comm").read_text().strip() for t in Path(f"/proc/{pid}/task").iterdir()}
    assert {"rx-0", "rx-1", "rx-2", "rx-3"} <= names and "rx-4" not in names, names
    t_term = time.monotonic()
    procs.signal(ids[0], signal.SIGTERM)
    sock.settimeout(5.0)
    while not stopping:
        lines = sock.recv(4096).decode().split("\n")
        stopping = [line for line in lines if line == "STOPPING=1"]
    assert procs.wait(ids[0], 30.0) == 0  # how fast: adacov bench fleet (SIGTERM -> exit)
    log = procs.log_text(ids[0])
    assert "base stopped (interlock latched" in log
    # its last word on the bus: stopped, zero velocity
    last = [m for _, _, m in observer.since(t_term) if m.robot == ids[0]][-1]
    assert last.mode == "stopped" and last.velocity == (0.0, 0.0)
    # its liveliness token went with it
    assert poll(lambda: observer.alive.get(ids[0]) is False, 5.0)


def test_sigint_also_stops_cleanly(procs: Processes, observer: Observer, fleet_file: Any) -> None:
    config, ids = fleet_file(1)
    procs.start(ids[0], daemon_cmd(config, ids[0]))
    assert observer.wait_for(lambda s: ids[0] in s, 30.0) is not None
    procs.signal(ids[0], signal.SIGINT)
    assert procs.wait(ids[0], 5.0) == 0
    assert "base stopped" in procs.log_text(ids[0])


def test_sigusr1_dumps_every_thread_and_the_daemon_runs_on(
    procs: Processes, observer: Observer, fleet_file: Any
) -> None:
    config, ids = fleet_file(1)
    procs.start(ids[0], daemon_cmd(config, ids[0]))
    assert observer.wait_for(lambda s: ids[0] in s, 30.0) is not None
    procs.signal(ids[0], signal.SIGUSR1)
    # faulthandler's dump: one "Thread 0x…" block per thread, the loop's among them
    assert poll(lambda: procs.log_text(ids[0]).count("Thread 0x") >= 2, 10.0)
    assert "daemon.py" in procs.log_text(ids[0])
    seen = observer.fresh().get(ids[0])
    assert seen is not None
    assert observer.wait_for(lambda s: ids[0] in s and s[ids[0]].seq > seen.seq + 5, 10.0)
    procs.signal(ids[0], signal.SIGTERM)
    assert procs.wait(ids[0], 5.0) == 0
