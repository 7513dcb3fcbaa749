"""``adacov fleet start|pause|stop|estop|clear``: send an operator command and wait for it to hold.

The command goes out reliably (``kind="cmd"``) to ``adacov/<fleet>/cmd`` or, with ``--robot``,
to ``adacov/<fleet>/cmd/<robot>``. Success is every addressed robot *reporting* the new mode in a
state received after the command: a command that was sent but not obeyed is a failure (exit 1).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from adacov.tools.ops.bus import add_bus_arguments

#: the mode each command leads to (runtime/modes.py ModeMachine); ``clear`` turns estop and
#: fault into paused and leaves every other mode as it is, so it succeeds once neither is left
EXPECTED_MODE = {
    "start": "running",
    "pause": "paused",
    "stop": "stopped",
    "estop": "estop",
    "clear": "paused",
}
LATCHED = ("estop", "fault")


def obeyed(command: str, mode: str) -> bool:
    """Whether a robot reporting ``mode`` has done what ``command`` asks."""
    if command == "clear":
        return mode not in LATCHED
    return mode == EXPECTED_MODE[command]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("command", choices=tuple(EXPECTED_MODE))
    parser.add_argument(
        "--robot", action="append", default=[], metavar="ID", help="address one robot (repeatable)"
    )
    add_bus_arguments(parser, identity="operator")
    parser.add_argument(
        "--timeout", type=float, default=3.0, metavar="S", help="wait this long for the new mode"
    )
    parser.add_argument(
        "--discover", type=float, default=1.5, metavar="S", help="max. time to find the robots"
    )
    parser.add_argument("--json", action="store_true", help="print the outcome as JSON")


@dataclass
class Outcome:
    robot: str
    ok: bool
    mode: str | None
    reason: str  # "ok", "no state", "lost", "mode <m>"
    after_s: float | None


class CommandWaiter:
    """Which addressed robots have reported ``EXPECTED_MODE[command]`` since ``sent_at``.

    ``latest(robot) -> (StateMsg | None, recv_time | None, token | None)`` is FleetView.latest.
    """

    def __init__(
        self,
        command: str,
        robots: Iterable[str],
        sent_at: float,
        latest: Callable[[str], tuple[Any, float | None, bool | None]],
    ) -> None:
        self.command = command
        self.robots = sorted(set(robots))
        self.sent_at = sent_at
        self._latest = latest
        self._done_at: dict[str, float] = {}
        self._mode: dict[str, str] = {}

    def outcome(self, robot: str) -> Outcome:
        msg, recv, token = self._latest(robot)
        if robot in self._done_at:
            after = self._done_at[robot] - self.sent_at
            return Outcome(robot, True, self._mode[robot], "ok", after)
        fresh = msg is not None and recv is not None and recv >= self.sent_at
        if fresh and obeyed(self.command, msg.mode):
            assert recv is not None
            self._done_at[robot] = recv
            self._mode[robot] = msg.mode
            return Outcome(robot, True, msg.mode, "ok", recv - self.sent_at)
        mode = None if msg is None else msg.mode
        if token is False:
            return Outcome(robot, False, mode, "lost", None)
        if msg is None:
            return Outcome(robot, False, None, "no state", None)
        hint = (
            " (latched: send clear first)"
            if mode in LATCHED and self.command not in ("estop", "clear")
            else ""
        )
        return Outcome(robot, False, mode, f"mode {mode}{hint}", None)

    def pending(self) -> list[str]:
        return [r for r in self.robots if not self.outcome(r).ok]

    def hopeless(self) -> bool:
        """Every robot still pending has lost its liveliness token: no point waiting on."""
        out = [self.outcome(r) for r in self.robots]
        waiting = [o for o in out if not o.ok]
        return bool(waiting) and all(o.reason == "lost" for o in waiting)


def discover(view: Any, wanted: Iterable[str], window_s: float, clock: Callable[[], float]) -> None:
    """Poll until every ``wanted`` robot has a state, or (fleet-wide) the alive set settles."""
    wanted = list(wanted)
    deadline = clock() + window_s
    last, settled_at = None, clock()
    while clock() < deadline:
        if wanted and all(view.latest(r)[0] is not None for r in wanted):
            return
        alive = tuple(view.alive_robots())
        if alive != last:
            last, settled_at = alive, clock()
        elif not wanted and alive and clock() - settled_at >= 0.4:
            return
        time.sleep(0.05)


def send(bus: Any, fleet: str, command: str, target: str | None, seq: int) -> None:
    from adacov.runtime.commands import CommandMsg, encode_command
    from adacov.runtime.messages import cmd_key

    sender = f"adacov-fleet@{socket.gethostname()}:{os.getpid()}"
    msg = CommandMsg(command=command, target=target, sender=sender, seq=seq, stamp_s=time.time())
    bus.put(cmd_key(fleet, target), encode_command(fleet, msg), kind="cmd")


def run(args: argparse.Namespace) -> int:
    from adacov.runtime.config import parse_or_exit
    from adacov.tools.ops.bus import choose_fleet, load_ops_config, open_bus
    from adacov.tools.ops.observer import Observer

    cfg = parse_or_exit(lambda: load_ops_config(args))
    parse_or_exit(cfg.coverage_params)  # a broken config file is reported, not half-used
    clock = time.monotonic
    bus = open_bus(cfg, roles=("operator",))  # only an operator's commands are let in
    fleet = choose_fleet(cfg, bus)  # no --fleet: the one fleet on the bus
    with Observer(bus, fleet, keep=False) as obs:
        view = obs.view
        discover(view, args.robot or cfg.roster, args.discover, clock)
        robots = args.robot or sorted({*cfg.roster, *view.alive_robots()})
        if not robots:
            print(f"fleet '{fleet}': no robot found at {', '.join(cfg.connect)}", file=sys.stderr)
            return 1
        outcomes = _command(obs.bus, view, fleet, args, robots, clock)
    return _report(args, outcomes)


def _command(
    bus: Any, view: Any, fleet: str, args: argparse.Namespace, robots: list[str], clock: Any
) -> list[Outcome]:
    sent_at = clock()
    targets: list[str | None] = list(args.robot) if args.robot else [None]
    for seq, target in enumerate(targets):
        send(bus, fleet, args.command, target, seq)
    waiter = CommandWaiter(args.command, robots, sent_at, view.latest)
    deadline, resend_at, seq = sent_at + args.timeout, sent_at + 1.0, len(targets)
    while waiter.pending() and clock() < deadline and not waiter.hopeless():
        if clock() >= resend_at:  # a robot that joined late or dropped the first one
            for robot in waiter.pending():
                send(bus, fleet, args.command, robot, seq)
                seq += 1
            resend_at += 1.0
        time.sleep(0.02)
    return [waiter.outcome(r) for r in waiter.robots]


def _report(args: argparse.Namespace, outcomes: list[Outcome]) -> int:
    failed = [o for o in outcomes if not o.ok]
    if args.json:
        print(json.dumps({"command": args.command, "robots": [o.__dict__ for o in outcomes]}))
    else:
        for o in outcomes:
            took = f" after {o.after_s * 1000:.0f} ms" if o.after_s is not None else ""
            print(
                f"{o.robot:>12}  {'ok' if o.ok else 'FAILED':6}  {o.mode or '-':8} {o.reason}{took}"
            )
    if failed:
        names = ", ".join(f"{o.robot} ({o.reason})" for o in failed)
        print(f"{args.command}: not confirmed by {names}", file=sys.stderr)
        return 1
    return 0
