"""``adacov daemon``: one robot's onboard process — config, drivers, zenoh, the 10 Hz loop.

Start-up order: validate the whole config (exit 2 before any port is touched), open the drivers
(exit 3), open zenoh (exit 3), then ``READY=1``. Safety rules of docs/safety.md (modes and the motor
interlock: runtime/modes.py). Exit codes: 0 clean stop (SIGTERM/SIGINT), 2 config error, 3
hardware or network unavailable, 4 unrecoverable fault (ticks kept failing, or the base's link
stayed down; systemd restarts us).

On SIGTERM/SIGINT the base is stopped first, a last state (mode ``stopped``) is published, then
the liveliness token and the session go. Commands act within 200 ms: the loop applies them at its
10 Hz tick, and an ``estop`` also latches the interlock and stops the base from a small safety
thread the moment it is received (the zenoh callback itself only validates and sets flags, so it
never waits on the serial port).
"""

from __future__ import annotations

import argparse
import faulthandler
import gc
import logging
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING

from adacov.runtime import daemon_start

if TYPE_CHECKING:
    from adacov.drivers.base import BaseDriver, Driver, LightSensor
    from adacov.runtime.bus_health import IsolationWatch
    from adacov.runtime.commands import CommandMsg
    from adacov.runtime.daemon_config import DaemonConfig
    from adacov.runtime.daemon_loop import ControlLoop
    from adacov.runtime.modes import MotorGuard
    from adacov.runtime.robot import Robot
    from adacov.runtime.supervisor import Supervisor
    from adacov.runtime.zenoh_bus import ZenohBus

EXIT_OK, EXIT_CONFIG, EXIT_HARDWARE, EXIT_FAULT = 0, 2, 3, 4
EPILOG = """\
exit codes:
  0  clean stop (SIGTERM or SIGINT; the base was stopped first)
  2  config error (printed as 'config error: <key path>: ...'; no port was opened)
  3  hardware or network unavailable (a driver or the zenoh session failed to open, the
     base sent no odometry within daemon.first_odom_timeout_s, or a certificate of
     bus.security is missing, expired or not signed by the fleet's CA)
  4  unrecoverable fault (ticks kept failing for daemon.fault_exit_s, or the base's link was
     down for daemon.link_exit_s; systemd restarts it)
"""
log = logging.getLogger("adacov.daemon")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = EPILOG
    parser.add_argument("--config", required=True, metavar="FILE", help="robot or fleet YAML")
    parser.add_argument("--robot", metavar="ID", help="robot of a fleet file (or override id)")
    parser.add_argument(
        "--epoch",
        type=float,
        metavar="UNIX_TIME",
        help="time zero of a loopback truth (wall clock; shared by a demo's daemons so their "
        "light switches at the same moment; default: this daemon's start)",
    )
    parser.add_argument(
        "--check",
        action="store_true",
        help="validate the config, print a summary and exit (0 or 2)",
    )
    parser.add_argument("--log-level", default="INFO", help="DEBUG, INFO, WARNING (default INFO)")


#: zenoh's runtime config (RON) for a daemon unless $ZENOH_RUNTIME is set
ZENOH_RUNTIME = "(rx: (worker_threads: 4))"


def run(args: argparse.Namespace) -> int:
    faulthandler.enable()  # a watchdog abort (SIGABRT) dumps every thread's stack to the journal
    # `kill -USR1 PID` dumps them too and the daemon goes on: what a hung daemon is doing
    faulthandler.register(signal.SIGUSR1, all_threads=True, chain=False)
    # zenoh's callback threads (commands, liveliness) take the GIL too; with the default 5 ms
    # switch interval the loop, waking at its deadline, could wait that long for it
    sys.setswitchinterval(0.0005)
    # four zenoh receive workers (default 2): zenoh closes a TCP link with a blocking 10 s
    # SO_LINGER, and the close of a link to a frozen or unreachable peer (unsent bytes queued)
    # holds its worker meanwhile; with one worker no link was read for those seconds, and every
    # peer went stale (docs/protocol.md). Idle workers cost nothing; the environment may override
    os.environ.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)
    logging.basicConfig(
        stream=sys.stderr, level=args.log_level.upper(), format="%(levelname)s %(message)s"
    )
    from adacov.runtime.config import ConfigError
    from adacov.runtime.daemon_config import load_daemon_config

    try:
        cfg = load_daemon_config(args.config, args.robot)
    except ConfigError as exc:
        print(f"config error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    if args.check:
        print(f"{cfg.source}: robot {cfg.robot_id} of fleet {cfg.fleet}: config ok")
        return EXIT_OK
    daemon = Daemon(cfg, epoch_unix=args.epoch)
    code = daemon.main()
    if daemon.bus is not None and daemon.bus.close_unfinished:
        # the base is stopped and the last state sent; a zenoh close still blocked in a link's
        # linger would hold the interpreter's exit: leave now (the exit closes the sockets)
        logging.shutdown()
        sys.stdout.flush()
        os._exit(code)
    return code


class Daemon:
    """Owns drivers, bus and robot for one process lifetime; ``main()`` returns the exit code."""

    def __init__(self, cfg: DaemonConfig, *, epoch_unix: float | None = None) -> None:
        from adacov.runtime.commands import CommandValidator
        from adacov.runtime.notify import Notifier

        self.cfg = cfg
        self.clock: Callable[[], float] = time.monotonic
        self.wall_clock: Callable[[], float] = time.time  # only to place the loop's phase
        self.epoch = daemon_start.monotonic_epoch(epoch_unix)
        self.notifier = Notifier.from_env()
        self.stop_requested = threading.Event()
        self.sleep: Callable[[float], object] = self.stop_requested.wait  # a stop wakes it
        self.estop_now = threading.Event()
        self.commands: deque[CommandMsg] = deque(maxlen=64)
        self.cmd_validator = CommandValidator(cfg.fleet)
        self.guard: MotorGuard | None = None
        self.supervisor: Supervisor | None = None
        self.robot: Robot | None = None
        self.loop: ControlLoop | None = None
        self.exit_code = EXIT_OK
        self.stop_time: float | None = None  # when SIGTERM/SIGINT arrived
        self.bus: ZenohBus | None = None  # set once the bus is built (run() checks its close)
        self._foreign_seen: set[str] = set()
        self._suspects_logged: set[str] = set()
        self.isolation: IsolationWatch | None = None  # once the bus is open

    # -- start-up ---------------------------------------------------------------------------

    def build_drivers(self) -> tuple[BaseDriver, LightSensor]:
        """Construct (no I/O) the base and light with the runtime-injected arguments."""
        from adacov.runtime.assembly import build_drivers

        return build_drivers(self.cfg, clock=self.clock, epoch=self.epoch)

    def main(self) -> int:
        """Run the daemon; an unexpected error (a bug) still stops the base and exits 4."""
        try:
            return self._main()
        except Exception:
            log.exception("unexpected error: exiting %d", EXIT_FAULT)
            return EXIT_FAULT

    def supervise(self, base: BaseDriver) -> tuple[MotorGuard, Supervisor]:
        """The motor interlock around ``base`` and the Supervisor deciding over it."""
        self.guard, self.supervisor = daemon_start.supervise(base, self.cfg.options)
        return self.guard, self.supervisor

    def _main(self) -> int:
        from adacov.runtime.signals import StopSignals

        with StopSignals(self._on_stop_signal):
            return self._run_installed()

    def _run_installed(self) -> int:
        from adacov.drivers.base import DriverError
        from adacov.runtime.bus_security import certificates_ok

        if not certificates_ok(self.cfg.bus, self.cfg.robot_id):
            return EXIT_HARDWARE
        base, light = self.build_drivers()
        guard, _ = self.supervise(base)
        try:
            guard.open()
            light.open()
            self.wait_first_odometry(guard)
        except (DriverError, OSError) as exc:
            print(f"hardware unavailable: {type(exc).__name__}: {exc}", file=sys.stderr)
            self._close_quietly(light, guard)
            return EXIT_HARDWARE
        if self.stop_requested.is_set():
            self._close_quietly(light, guard)
            return EXIT_OK
        try:
            return self._with_bus(light)
        finally:
            self._close_quietly(light, guard)

    def wait_first_odometry(self, guard: MotorGuard) -> None:
        """Poll until the base delivers odometry (DriverTimeout after the configured limit)."""
        daemon_start.wait_first_odometry(
            guard, self.cfg, clock=self.clock, sleep=self.sleep, stop_requested=self.stop_requested
        )

    def _with_bus(self, light: LightSensor) -> int:
        from adacov.runtime.zenoh_bus import ZenohBus

        bus = self.bus = ZenohBus(self.cfg.bus)
        try:
            bus.open()
        except Exception as exc:  # zenoh.ZError: bad endpoint, port in use
            print(f"network unavailable: zenoh: {exc}", file=sys.stderr)
            return EXIT_HARDWARE
        try:
            return self._with_robot(bus, light)
        finally:
            bus.close()

    def _with_robot(self, bus: ZenohBus, light: LightSensor) -> int:
        from adacov.runtime.assembly import build_safety
        from adacov.runtime.bus_health import isolation_watch
        from adacov.runtime.messages import cmd_expr
        from adacov.runtime.robot import Robot

        cfg = self.cfg
        assert self.guard is not None
        self.robot = Robot(
            robot_id=cfg.robot_id,
            fleet=cfg.fleet,
            params=cfg.params,
            base=self.guard,
            light=light,
            bus=bus,
            clock=self.clock,
            lux_per_unit=cfg.lux_per_unit,
            stale_after_s=cfg.options.stale_after_s,
            peer_hold_s=cfg.options.peer_hold_s,
            reading_max_age_s=cfg.options.odom_max_age_s,  # the one place odometry age is judged
            odom_origin=cfg.odom_origin,
            deferred=True,  # the loop drains the newest state per peer, stamped at arrival
            safety=build_safety(cfg),
            max_payload_bytes=cfg.bus.max_payload_bytes,
            seq_window=cfg.bus.seq_window,
            suspect_after_s=cfg.options.suspect_after_s,
        )
        self.robot.open()
        bus.subscribe_sourced(cmd_expr(cfg.fleet), self._on_command)
        self.isolation = isolation_watch(bus, cfg.bus, self.clock())
        safety = threading.Thread(target=self._safety_worker, name="estop", daemon=True)
        safety.start()
        try:
            # start-up objects (numpy, zenoh, config) need no more collecting: keep them out of
            # the cyclic GC's generations so a full collection in the loop stays short
            gc.freeze()
            loop = self.control_loop(self.robot)
            self.notifier.ready(loop.status_text())
            log.info("%s ready: %s, fleet %s", cfg.robot_id, loop.status_text(), cfg.fleet)
            phase = cfg.options.phase_ms
            self.exit_code = loop.run(None if phase is None else phase / 1000.0)
            return self.exit_code
        finally:
            self._shutdown()

    def control_loop(self, robot: Robot) -> ControlLoop:
        """The loop over ``robot`` with this daemon's supervisor, clock and commands."""
        from adacov.runtime.daemon_loop import ControlLoop
        from adacov.runtime.loop import Scheduler

        assert self.supervisor is not None
        sched = Scheduler(
            self.cfg.params.dt, clock=self.clock, sleep=self.sleep, wall_clock=self.wall_clock
        )
        self.loop = ControlLoop(
            robot=robot, supervisor=self.supervisor, scheduler=sched, notifier=self.notifier,
            commands=self.commands, stop_requested=self.stop_requested,
            overrun_limit_s=self.cfg.options.overrun_limit_s, on_foreign=self.after_tick,
            bus_status=self.bus_status_text,
        )  # fmt: skip
        return self.loop

    def _shutdown(self) -> None:
        """Stop the base first, then withdraw from the fleet; never raises."""
        self.notifier.stopping("stopping")
        self.stop_requested.set()
        self.estop_now.set()  # lets the safety thread return
        assert self.guard is not None and self.robot is not None
        try:
            self.guard.inhibit()
            log.info("%s: base stopped (interlock latched)", self.cfg.robot_id)
        except Exception:
            log.exception("stopping the base failed (its own watchdog stops it)")
        report = self.supervisor.report() if self.supervisor is not None else None
        try:  # a last state, so the fleet sees a deliberate halt rather than a silence
            self.robot.tick(drive=False, mode="stopped", supervision=report)
        except Exception as exc:  # drivers unreadable (link down): the last state, stopped
            if report is None or not self.robot.publish_held(mode="stopped", supervision=report):
                log.warning("no final state published: %s", exc)
        try:
            self.robot.close()  # stops the base again, withdraws the token, closes drivers, zenoh
        except Exception:
            log.exception("closing the robot failed")
        took = time.monotonic() - (self.stop_time or time.monotonic())
        log.info(
            "%s stopped (exit %d), %.0f ms after the signal",
            self.cfg.robot_id,
            self.exit_code,
            took * 1000,
        )

    # -- threads other than the loop ---------------------------------------------------------

    def _on_stop_signal(self, signum: int) -> None:
        """SIGTERM/SIGINT, on the signal thread (runtime/signals.py: never in the handler,
        where setting an event the loop waits on can deadlock): the interlock latches, the loop
        wakes from its sleep, stops the base and shuts down."""
        self.stop_time = self.stop_time or time.monotonic()
        if self.guard is not None:
            self.guard.latch()
        self.stop_requested.set()

    def _on_command(self, key: str, payload: bytes, sender: str | None = None) -> None:
        """Zenoh callback: validate, queue; an estop also latches the interlock at once.
        ``sender``: the certificate CN of the link it came on, else ``zid <id>`` (the bus's)."""
        cmd = self.cmd_validator.validate(key, payload)
        if cmd is None or (cmd.target is not None and cmd.target != self.cfg.robot_id):
            return
        if cmd.command == "estop" and self.guard is not None:
            self.guard.latch()
            self.estop_now.set()
        self.commands.append(cmd)
        who = sender or "unknown"
        log.info("command %s from %s (says it is %r)", cmd.command, who, cmd.sender)
        if self.robot is not None:
            self.robot.bus_status.update(last_command=cmd.command, command_sender=who)

    def after_tick(self) -> None:
        """After each tick: foreign peers logged, the isolation flag into the next state."""
        self.report_foreign()
        if self.isolation is not None and self.robot is not None:
            self.robot.bus_status["isolated"] = self.isolation.update(self.clock())

    def bus_status_text(self) -> str:
        if self.isolation is not None and self.isolation.isolated:
            return ", ISOLATED: no bus peer (endpoints? certificates?)"
        return ""

    def _safety_worker(self) -> None:
        while True:
            self.estop_now.wait()
            self.estop_now.clear()
            if self.stop_requested.is_set() or self.guard is None:
                return
            try:
                self.guard.stop()
            except Exception:
                log.exception("estop: base.stop() failed; the loop stops it at its next tick")

    # -- helpers -----------------------------------------------------------------------------

    def report_foreign(self) -> None:
        """Log, once per robot, peers whose coverage config fingerprint differs from ours."""
        assert self.robot is not None
        for robot, fp in self.robot.validator.foreign.items():
            if robot not in self._foreign_seen:
                self._foreign_seen.add(robot)
                log.warning("ignoring %s: config fingerprint %s is not ours", robot, fp)
        self._report_suspects()

    def _report_suspects(self) -> None:
        """Log when a peer becomes a suspect (its estimate keeps disagreeing) and when cleared."""
        assert self.robot is not None
        now = set(self.robot.disagreement.suspects)
        for robot in sorted(now - self._suspects_logged):
            log.warning("suspect %s: its estimate keeps disagreeing with the fleet's", robot)
        for robot in sorted(self._suspects_logged - now):
            log.info("%s agrees again: no longer a suspect", robot)
        self._suspects_logged = now

    @staticmethod
    def _close_quietly(*drivers: Driver) -> None:
        for d in drivers:
            try:
                d.close()
            except Exception:
                log.exception("closing %s failed", type(d).__name__)
