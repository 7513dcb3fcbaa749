"""``NetLab``: network namespaces on one machine, one TAP device each, joined by the relay.

Side ``k`` (0-based) of a lab gets the namespace ``<name>-<side>`` with ``lo`` up and a TAP device
``nl0`` holding ``10.99.0.<k+1>/24``; addresses exist only inside these namespaces. The relay
(relay.py) forwards between the TAPs and impairs each path. This kernel has no ``sch_netem``
(``tc qdisc add ... netem`` fails with "Specified qdisc kind is unknown"), so the impairment is
done in user space on every kernel; ``netem_available()`` says whether the kernel has it.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

RUN_DIR = Path("/run/adacov-netlab")
SUBNET = "10.99.0"
DEVICE = "nl0"


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check)


def unavailable() -> str | None:
    """Why namespaces cannot be made here (None: they can): root, ``ip`` and /dev/net/tun."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    if not os.path.exists("/dev/net/tun"):
        return "no /dev/net/tun (TAP devices)"
    probe = f"adacov-probe-{os.getpid()}"
    made = _ip("netns", "add", probe, check=False)
    if made.returncode != 0:
        return f"`ip netns add` failed: {made.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


def netem_available() -> bool:
    """Whether ``tc ... netem`` works on this kernel (tried on lo of a scratch namespace)."""
    probe = f"adacov-netem-{os.getpid()}"
    if shutil.which("tc") is None or _ip("netns", "add", probe, check=False).returncode:
        return False
    try:
        cmd = ["ip", "netns", "exec", probe, "tc", "qdisc", "add", "dev", "lo", "root", "netem"]
        return subprocess.run(cmd, capture_output=True).returncode == 0
    finally:
        _ip("netns", "del", probe, check=False)


class NetLabError(RuntimeError):
    """A namespace, device or the relay could not be set up, or a relay request failed."""


class NetLab:
    """``with NetLab("nl1", ["a", "b", "tools"]) as lab:`` ... every namespace gone afterwards."""

    def __init__(self, name: str, sides: Sequence[str], *, seed: int | None = None) -> None:
        if not sides or len(set(sides)) != len(sides) or len(sides) > 250:
            raise ValueError("sides: 1 to 250 distinct names")
        self.name, self.sides, self.seed = name, list(sides), seed
        self.dir = RUN_DIR / name
        self.control = self.dir / "control.sock"
        self.relay: subprocess.Popen[str] | None = None

    def netns(self, side: str) -> str:
        return f"{self.name}-{side}"

    def address(self, side: str) -> str:
        return f"{SUBNET}.{self.sides.index(side) + 1}"

    def prefix(self, side: str) -> list[str]:
        """Prepend to a command to run it in ``side``'s namespace."""
        return ["ip", "netns", "exec", self.netns(side)]

    def up(self) -> NetLab:
        try:
            for side in self.sides:
                self._make_side(side)
            self._start_relay()
        except Exception:
            self.down()
            raise
        return self

    def _make_side(self, side: str) -> None:
        ns = self.netns(side)
        _ip("netns", "del", ns, check=False)  # a leftover of a killed lab
        steps = [
            ("netns", "add", ns),
            ("-n", ns, "link", "set", "lo", "up"),
            ("-n", ns, "tuntap", "add", "dev", DEVICE, "mode", "tap"),
            ("-n", ns, "addr", "add", f"{self.address(side)}/24", "dev", DEVICE),
            ("-n", ns, "link", "set", DEVICE, "up"),
        ]
        for step in steps:
            done = _ip(*step, check=False)
            if done.returncode != 0:
                raise NetLabError(f"ip {' '.join(step)}: {done.stderr.strip()}")

    def _start_relay(self) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        cmd = [sys.executable, "-m", "adacov.tools.netlab.relay", "--control", str(self.control)]
        cmd += [a for s in self.sides for a in ("--port", f"{s}={self.netns(s)}:{DEVICE}")]
        cmd += [] if self.seed is None else ["--seed", str(self.seed)]
        self.relay = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
        line = self.relay.stdout.readline() if self.relay.stdout else ""
        if line.strip() != "relay ready":
            raise NetLabError(f"the relay did not start (exit {self.relay.poll()})")

    def down(self) -> None:
        """Stop the relay and delete every namespace (their processes' sockets go with them)."""
        if self.relay is not None and self.relay.poll() is None:
            self.relay.terminate()
            try:
                self.relay.wait(5.0)
            except subprocess.TimeoutExpired:
                self.relay.kill()
                self.relay.wait()
        for side in self.sides:
            _ip("netns", "del", self.netns(side), check=False)
        shutil.rmtree(self.dir, ignore_errors=True)

    def __enter__(self) -> NetLab:
        return self.up()

    def __exit__(self, *exc: object) -> None:
        self.down()

    def request(self, **fields: Any) -> dict[str, Any]:
        return request(self.control, fields)

    def impair(
        self,
        loss: float = 0.0,
        delay_ms: float = 0.0,
        jitter_ms: float = 0.0,
        src: str | None = None,
        dst: str | None = None,
    ) -> dict[str, Any]:
        """Impair src -> dst (None: every port); impair(src=a, dst=b) is one way only."""
        fields = {"loss": loss, "delay_ms": delay_ms, "jitter_ms": jitter_ms}
        return self.request(op="impair", src=src, dst=dst, **fields)

    def partition(self, *groups: Sequence[str]) -> dict[str, Any]:
        return self.request(op="partition", groups=[list(g) for g in groups])

    def heal(self) -> dict[str, Any]:
        return self.request(op="heal")

    def status(self) -> dict[str, Any]:
        return self.request(op="status")


def request(control: Path, fields: dict[str, Any], timeout_s: float = 5.0) -> dict[str, Any]:
    """One request to a running relay's control socket; a refused request is a NetLabError."""
    with socket.socket(socket.AF_UNIX) as sock:
        sock.settimeout(timeout_s)
        try:
            sock.connect(str(control))
            sock.sendall((json.dumps(fields) + "\n").encode())
            reply = json.loads(sock.makefile().readline() or "{}")
        except (OSError, ValueError) as exc:
            raise NetLabError(f"relay at {control}: {exc}") from exc
    if not reply.get("ok"):
        raise NetLabError(str(reply.get("error", "no reply")))
    return dict(reply)


def wait_gone(path: Path, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while path.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    return not path.exists()
