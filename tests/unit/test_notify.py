"""sd_notify over a real datagram socket (path and abstract namespace); the watchdog rate."""

from __future__ import annotations

import os
import socket
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from adacov.runtime.notify import Notifier, watchdog_interval_s


@pytest.fixture(params=["path", "abstract"])
def listener(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[tuple[str, socket.socket]]:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    if request.param == "path":
        address = str(tmp_path / "notify.sock")
        sock.bind(address)
    else:
        name = f"adacov-test-{uuid.uuid4().hex}"
        sock.bind(b"\0" + name.encode())
        address = "@" + name
    sock.settimeout(2.0)
    yield address, sock
    sock.close()


def recv(sock: socket.socket) -> list[str]:
    return sock.recv(4096).decode().split("\n")


def test_ready_status_stopping(listener: tuple[str, socket.socket]) -> None:
    address, sock = listener
    n = Notifier(address)
    assert n.ready("paused, 0 peers")
    assert recv(sock) == ["READY=1", f"MAINPID={os.getpid()}", "STATUS=paused, 0 peers"]
    assert not n.status("paused, 0 peers")  # unchanged: nothing sent
    assert n.status("running, 3 peers")
    assert recv(sock) == ["STATUS=running, 3 peers"]
    assert n.stopping("stopping")
    assert recv(sock) == ["STOPPING=1", "STATUS=stopping"]
    assert n.sent == 3 and n.errors == 0
    n.close()


def test_watchdog_rate_follows_interval(listener: tuple[str, socket.socket]) -> None:
    address, sock = listener
    n = Notifier(address, watchdog_s=0.5)
    # a 10 Hz loop calling watchdog() every tick for 3 s pings at 2 Hz
    sent = [n.watchdog(now=k * 0.1) for k in range(30)]
    assert sum(sent) == 6
    assert [k for k, s in enumerate(sent) if s] == [0, 5, 10, 15, 20, 25]
    sock.setblocking(False)
    assert [sock.recv(64) for _ in range(6)] == [b"WATCHDOG=1"] * 6


def test_no_watchdog_without_interval(listener: tuple[str, socket.socket]) -> None:
    address, _ = listener
    assert not Notifier(address).watchdog(now=1.0)


def test_disabled_without_socket() -> None:
    n = Notifier("")
    assert not n.enabled
    assert not n.ready() and not n.watchdog(now=0.0) and n.errors == 0


def test_unreachable_socket_is_counted_not_raised(tmp_path: Path) -> None:
    n = Notifier(str(tmp_path / "nobody-listens"), watchdog_s=0.1)
    assert not n.ready()
    assert not n.watchdog(now=0.0)
    assert n.errors == 2


def test_watchdog_interval_from_env() -> None:
    pid = str(os.getpid())
    assert watchdog_interval_s({"WATCHDOG_USEC": "5000000", "WATCHDOG_PID": pid}) == 2.5
    assert watchdog_interval_s({"WATCHDOG_USEC": "5000000"}) == 2.5
    assert watchdog_interval_s({"WATCHDOG_USEC": "5000000", "WATCHDOG_PID": "1"}) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "junk"}) is None
    assert watchdog_interval_s({}) is None
