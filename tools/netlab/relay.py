"""The relay process: forwards Ethernet frames between TAP devices in several network namespaces
through a ``Switch`` (loss, delay, jitter, partitions), and takes commands on a Unix socket.

``python -m adacov.tools.netlab.relay --control SOCK --port NAME=NETNS:DEV ...`` (started by
``NetLab``). One JSON request per connection, one JSON reply: ``{"op": "impair", "loss": 0.3,
"delay_ms": 50, "jitter_ms": 0, "src": "a", "dst": "b"}``, ``{"op": "partition", "groups":
[["a"], ["b"]]}``, ``{"op": "heal"}``, ``{"op": "status"}``. Prints ``relay ready`` once every
device is attached and the socket listens.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import selectors
import signal
import socket
import sys
import time
from typing import Any

from adacov.tools.netlab.switch import Impairment, Switch
from adacov.tools.netlab.tap import open_tap

MAX_FRAME = 65536
TICK_S = 0.25
BURST = 64  # frames read from one device before looking at the others


def handle(switch: Switch, request: dict[str, Any]) -> dict[str, Any]:
    """Apply one control request; the reply is the switch's status or the error."""
    op = request.get("op")
    try:
        if op == "impair":
            imp = Impairment(
                float(request.get("loss", 0.0)),
                float(request.get("delay_ms", 0.0)),
                float(request.get("jitter_ms", 0.0)),
            )
            switch.impair(imp, request.get("src"), request.get("dst"))
        elif op == "partition":
            switch.partition([list(g) for g in request["groups"]])
        elif op == "heal":
            switch.heal()
        elif op != "status":
            return {"ok": False, "error": f"unknown op {op!r}"}
    except (ValueError, KeyError, TypeError) as exc:
        return {"ok": False, "error": str(exc)}
    return {"ok": True, **switch.status()}


class Relay:
    """The select loop: frames in, due frames out, control requests in between."""

    def __init__(self, switch: Switch, fds: dict[str, int], control: socket.socket) -> None:
        self.switch, self.fds, self.control = switch, fds, control
        self.sel = selectors.DefaultSelector()
        for name, fd in fds.items():
            self.sel.register(fd, selectors.EVENT_READ, name)
        self.sel.register(control, selectors.EVENT_READ, None)
        self.running = True

    def run(self) -> None:
        while self.running:
            nxt = self.switch.next_release()
            # bounded: a signal's handler runs, but select() resumes with the same timeout
            timeout = TICK_S if nxt is None else min(TICK_S, max(0.0, nxt - time.monotonic()))
            for key, _ in self.sel.select(timeout):
                if key.data is None:
                    self._serve()
                else:
                    self._read(key.data, key.fd)
            self._send(time.monotonic())

    def _read(self, name: str, fd: int) -> None:
        for _ in range(BURST):
            try:
                frame = os.read(fd, MAX_FRAME)
            except (BlockingIOError, InterruptedError):
                return
            self.switch.receive(name, frame, time.monotonic())

    def _send(self, now: float) -> None:
        for dst, frame in self.switch.due(now):
            try:
                os.write(self.fds[dst], frame)
            except (BlockingIOError, OSError):  # the kernel's queue is full or the link is down
                self.switch.counts["tx_dropped"] += 1

    def _serve(self) -> None:
        conn, _ = self.control.accept()
        with conn:
            conn.settimeout(2.0)
            try:
                reply = handle(self.switch, json.loads(conn.makefile().readline() or "{}"))
            except (OSError, ValueError) as exc:
                reply = {"ok": False, "error": f"bad request: {exc}"}
            with contextlib.suppress(OSError):  # the client went away; the relay goes on
                conn.sendall((json.dumps(reply) + "\n").encode())


def parse_port(text: str) -> tuple[str, str, str]:
    name, _, rest = text.partition("=")
    netns, _, dev = rest.partition(":")
    if not (name and netns and dev):
        raise argparse.ArgumentTypeError(f"expected NAME=NETNS:DEVICE, got {text!r}")
    return name, netns, dev


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="adacov-netlab-relay", description=__doc__)
    parser.add_argument("--control", required=True, help="Unix socket path for commands")
    parser.add_argument("--port", action="append", type=parse_port, required=True)
    parser.add_argument("--seed", type=int, default=None, help="seed of the loss/jitter draws")
    args = parser.parse_args(argv)
    fds = {name: open_tap(netns, dev) for name, netns, dev in args.port}
    switch = Switch(list(fds), random.Random(args.seed))
    with contextlib_unlink(args.control), socket.socket(socket.AF_UNIX) as control:
        control.bind(args.control)
        control.listen(8)
        relay = Relay(switch, fds, control)
        signal.signal(signal.SIGTERM, lambda *_: setattr(relay, "running", False))
        signal.signal(signal.SIGINT, lambda *_: setattr(relay, "running", False))
        print("relay ready", flush=True)
        relay.run()
    return 0


class contextlib_unlink:  # noqa: N801 - used like a contextlib helper
    """Removes a stale socket file before binding and the socket file afterwards."""

    def __init__(self, path: str) -> None:
        self.path = path

    def __enter__(self) -> None:
        if os.path.exists(self.path):
            os.unlink(self.path)

    def __exit__(self, *exc: object) -> None:
        if os.path.exists(self.path):
            os.unlink(self.path)


if __name__ == "__main__":
    sys.exit(main())
