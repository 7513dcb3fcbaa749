"""The daemon's 10 Hz control loop: timing, the order of one period, and what a failed tick means.

Per period: wait for the deadline (a late one is an ``overrun`` hold), apply queued operator
commands, drain the peers' states, let the Supervisor decide, tick the Robot (driving or not),
report to systemd. The decisions are the Supervisor's; the I/O is the Robot's.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable

from adacov.drivers.base import DriverLinkLost
from adacov.runtime.commands import CommandMsg
from adacov.runtime.loop import Scheduler, Tick
from adacov.runtime.notify import Notifier
from adacov.runtime.robot import Robot, RobotFault
from adacov.runtime.supervisor import TRANSIENT, Supervisor

log = logging.getLogger("adacov.daemon")
EXIT_OK, EXIT_FAULT = 0, 4


def hold_reason(exc: BaseException) -> str | None:
    """The transient condition behind a failed tick, or None when it is a fault."""
    if isinstance(exc, RobotFault) and exc.reason in TRANSIENT:
        return exc.reason
    return "link" if isinstance(exc, DriverLinkLost) else None


class ControlLoop:
    """Runs until ``stop_requested`` (returns 0) or the Supervisor gives up (returns 4)."""

    def __init__(
        self,
        *,
        robot: Robot,
        supervisor: Supervisor,
        scheduler: Scheduler,
        notifier: Notifier,
        commands: deque[CommandMsg],
        stop_requested: threading.Event,
        overrun_limit_s: float,
        on_foreign: Callable[[], None] = lambda: None,
        bus_status: Callable[[], str] = lambda: "",
    ) -> None:
        self.robot, self.supervisor, self.scheduler = robot, supervisor, scheduler
        self.notifier, self.commands = notifier, commands
        self.stop_requested = stop_requested
        self.overrun_limit_s = overrun_limit_s
        self.on_foreign = on_foreign
        self.bus_status = bus_status  # the bus's own warning for STATUS ("" when all is well)
        self.peer_count = 0  # fresh peers at the last tick
        self._last: Tick | None = None

    def run(self, phase_s: float | None = None) -> int:
        self.scheduler.start(phase_s=phase_s)
        while not self.stop_requested.is_set():
            tick = self.scheduler.wait()
            if self.stop_requested.is_set():
                break
            self.period(tick)
            why = self.supervisor.exit_reason(tick.actual_s)
            if why is not None:
                log.error("giving up: %s; exiting %d", why, EXIT_FAULT)
                return EXIT_FAULT
            self.notifier.watchdog(tick.actual_s)  # from the loop itself: a hung loop stops pinging
            self.notifier.status(self.status_text())
            self.scheduler.done(tick)
        return EXIT_OK

    def period(self, tick: Tick) -> None:
        """One period: overrun check, commands, peers, the decision and the Robot's tick."""
        self.check_overrun(tick)
        self.apply_commands()
        sup, now = self.supervisor, tick.actual_s
        try:
            self.robot.receive()  # the states that arrived since the last tick
            peers = self.robot.fresh_peers()  # once per period: holds, tick and STATUS share it
            self.peer_count = len(peers)
            sup.observe_peers(peers, now)
            self.robot.tick(
                drive=sup.may_drive(), mode=sup.modes.mode,
                loop_stats=self.loop_stats(), peers=peers, supervision=sup.report(),
            )  # fmt: skip
        except Exception as exc:
            self.tick_failed(now, exc)
            return
        sup.link_up(now)
        sup.tick_ran()
        self.on_foreign()

    def tick_failed(self, now: float, exc: Exception) -> None:
        """A transient failure holds (and the fleet still hears from us); anything else faults."""
        sup = self.supervisor
        reason = hold_reason(exc)
        if reason is not None:
            sup.observe(reason, True, now, str(exc))
            sup.tick_ran()  # a hold is not a failing tick: its own limits apply
        elif sup.tick_failed(now, f"{type(exc).__name__}: {exc}"):
            log.error("tick failed", exc_info=exc)
        try:
            self.robot.publish_held(
                mode=sup.modes.mode, supervision=sup.report(), loop_stats=self.loop_stats()
            )
        except Exception:
            log.exception("publishing the held state failed")

    def loop_stats(self) -> dict[str, float]:
        """The scheduler's statistics for the state's ``loop``, with ``publish_ms``: the last
        state's time from its stamp to the return of its put (what the sender adds to a state's
        latency: the state's encoding, the bus's put, and any preemption in between)."""
        lag_ms = round(1000.0 * self.robot.publish_lag_s, 3)
        return {**self.scheduler.stats(), "publish_ms": lag_ms}

    def check_overrun(self, tick: Tick) -> None:
        """A tick starting ``overrun_limit_s`` later than one period after the last: a hold."""
        last, self._last = self._last, tick
        if last is None:
            return
        gap = tick.actual_s - last.actual_s
        late = gap > self.scheduler.period_s + self.overrun_limit_s
        why = f"{gap * 1000:.0f} ms between ticks"
        self.supervisor.observe("overrun", late, tick.actual_s, why)

    def apply_commands(self) -> None:
        while self.commands:
            cmd = self.commands.popleft()
            self.supervisor.command(cmd.command, cmd.sender)

    def status_text(self) -> str:
        text = self.supervisor.status_text(self.peer_count, self.robot.peers_held)
        foreign = len(self.robot.validator.foreign)
        if foreign:
            text += f", {foreign} ignored (foreign config fingerprint)"
        suspects = self.robot.disagreement.suspects
        if suspects:
            text += f", suspect: {' '.join(suspects)} (estimate keeps disagreeing)"
        return text + self.bus_status()
