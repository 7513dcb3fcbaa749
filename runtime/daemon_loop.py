"""The daemon's 10 Hz control loop: commands, faults, the peer-loss hold, one Robot tick.

Every path that is not "running, healthy, with peers (or never had any)" ticks with
``drive=False``, which stops the base; faults and estops also latch the motor interlock.
"""

from __future__ import annotations

import logging
from typing import Any

from adacov.runtime.loop import Scheduler, Tick

log = logging.getLogger("adacov.daemon")
EXIT_FAULT = 4


def run_loop(d: Any) -> int:
    """Run until a stop is requested (returns 0) or ticks fail for too long (returns 4)."""
    sched = Scheduler(d.cfg.params.dt, clock=d.clock, sleep=d.sleep, wall_clock=d.wall_clock)
    phase = d.cfg.options.phase_ms
    sched.start(phase_s=None if phase is None else phase / 1000.0)
    last: Tick | None = None
    while not d.stop_requested.is_set():
        tick = sched.wait()
        if d.stop_requested.is_set():
            break
        check_overrun(d, sched, last, tick)
        last = tick
        apply_commands(d)
        if not one_tick(d, sched, tick):
            d.exit_code = EXIT_FAULT
            return EXIT_FAULT
        d.notifier.watchdog(tick.actual)  # from the loop itself: a hung loop stops the pings
        d.notifier.status(d.status_text())
        sched.done(tick)
    return d.exit_code


def check_overrun(d: Any, sched: Scheduler, last: Tick | None, tick: Tick) -> None:
    """A tick starting ``overrun_limit_s`` later than one period after the last is a fault."""
    if last is None:
        return
    gap = tick.actual - last.actual
    if gap > sched.period_s + d.cfg.options.overrun_limit_s:
        enter_fault(d, f"loop overrun: {gap * 1000:.0f} ms between ticks")


def apply_commands(d: Any) -> None:
    while d.commands:
        cmd = d.commands.popleft()
        before = d.modes.mode
        if not d.modes.command(cmd.command):
            log.warning("command %s refused in mode %s (from %s)", cmd.command, before, cmd.sender)
            continue
        if cmd.command == "estop":
            d.guard.inhibit()
        elif cmd.command == "clear":
            d.guard.release()
        if d.modes.mode != before:
            log.info("mode %s -> %s (%s from %s)", before, d.modes.mode, cmd.command, cmd.sender)


def enter_fault(d: Any, reason: str) -> None:
    d.guard.inhibit()
    if d.modes.mode not in ("fault", "estop"):
        log.error("fault: %s; motors stopped, send 'clear' to resume", reason)
    d.modes.fault(reason)


def should_drive(d: Any, peers: dict) -> bool:
    """Running, interlock released, and not holding for lost peers (docs/safety.md)."""
    if not d.modes.drives or d.guard.inhibited:
        return False
    holding = d.cfg.options.peer_loss_hold and d.robot.peers_seen and not peers
    if holding != d.holding:  # log the edges only: a partition may last minutes
        d.holding = holding
        if holding:
            log.warning("every peer is gone: holding position until one returns")
        else:
            log.info("peers are back: driving again")
    return not holding


def one_tick(d: Any, sched: Scheduler, tick: Tick) -> bool:
    """One Robot tick; an exception is a fault. False when failures outlasted fault_exit_s."""
    try:
        d.robot.receive()  # the states that arrived since the last tick
        peers = d.robot.fresh_peers()  # once per period: the hold, the tick and STATUS share it
        d.peer_count = len(peers)
        drive = should_drive(d, peers)
        d.robot.tick(drive=drive, mode=d.modes.mode, loop_stats=sched.stats(), peers=peers)
    except Exception as exc:
        enter_fault(d, f"{type(exc).__name__}: {exc}")
        if d._failing_since is None:
            d._failing_since = tick.actual
            log.exception("tick failed")
        return tick.actual - d._failing_since <= d.cfg.options.fault_exit_s
    d._failing_since = None
    report_foreign(d)
    return True


def report_foreign(d: Any) -> None:
    """Log, once per robot, peers whose coverage config fingerprint differs from ours."""
    for robot, fp in d.robot.validator.foreign.items():
        if robot not in d._foreign_seen:
            d._foreign_seen.add(robot)
            log.warning("ignoring %s: config fingerprint %s is not ours", robot, fp)
