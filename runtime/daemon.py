"""``adacov daemon``: one robot's onboard process — config, drivers, zenoh, the 10 Hz loop.

Start-up order: validate the whole config (exit 2 before any port is touched), open the drivers
(exit 3), open zenoh (exit 3), then ``READY=1``. Safety rules of docs/safety.md (modes and the motor
interlock: runtime/modes.py). Exit codes: 0 clean stop (SIGTERM/SIGINT), 2 config error, 3
hardware or network unavailable, 4 unrecoverable fault (ticks kept failing; systemd restarts us).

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
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from adacov.runtime.daemon_config import DaemonConfig

EXIT_OK, EXIT_CONFIG, EXIT_HARDWARE, EXIT_FAULT = 0, 2, 3, 4
EPILOG = """\
exit codes:
  0  clean stop (SIGTERM or SIGINT; the base was stopped first)
  2  config error (printed as 'config error: <key path>: ...'; no port was opened)
  3  hardware or network unavailable (a driver or the zenoh session failed to open, or a
     certificate of bus.security is missing, expired or not signed by the fleet's CA)
  4  unrecoverable fault (ticks kept failing for daemon.fault_exit_s; systemd restarts it)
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
ZENOH_RUNTIME = "(rx: (worker_threads: 1))"


def run(args: argparse.Namespace) -> int:
    faulthandler.enable()  # a watchdog abort (SIGABRT) dumps every thread's stack to the journal
    # zenoh's callback threads (commands, liveliness) take the GIL too; with the default 5 ms
    # switch interval the loop, waking at its deadline, could wait that long for it
    sys.setswitchinterval(0.0005)
    # one zenoh receive worker (default 2): a robot hears <= ~20 states per period, and each
    # thread woken per message competes with the loop for the CPU; the environment may override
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
    return Daemon(cfg, epoch_unix=args.epoch).main()


def monotonic_epoch(epoch_unix: float | None) -> float:
    """A wall-clock time zero converted once to the monotonic clock the drivers run on."""
    now_mono = time.monotonic()
    return now_mono if epoch_unix is None else now_mono - (time.time() - epoch_unix)


class Daemon:
    """Owns drivers, bus and robot for one process lifetime; ``main()`` returns the exit code."""

    def __init__(self, cfg: DaemonConfig, *, epoch_unix: float | None = None) -> None:
        from adacov.runtime.modes import ModeMachine
        from adacov.runtime.notify import Notifier

        self.cfg = cfg
        self.clock = time.monotonic
        self.wall_clock = time.time  # only to place the loop's phase (daemon.phase_ms)
        self.epoch = monotonic_epoch(epoch_unix)
        self.modes = ModeMachine(autostart=cfg.options.autostart)
        self.notifier = Notifier.from_env()
        self.stop_requested = threading.Event()
        self.sleep = self.stop_requested.wait  # the loop's sleep: a stop request wakes it
        self.estop_now = threading.Event()
        self.commands: deque[Any] = deque(maxlen=64)
        self.guard: Any = None
        self.robot: Any = None
        self.exit_code = EXIT_OK
        self._failing_since: float | None = None
        self.stop_time: float | None = None  # when SIGTERM/SIGINT arrived
        self.holding = False  # running, but every peer seen so far is gone (partition)
        self.peer_count = 0  # fresh peers at the last tick
        self._foreign_seen: set[str] = set()

    # -- start-up ---------------------------------------------------------------------------

    def build_drivers(self) -> tuple[Any, Any]:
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

    def _main(self) -> int:
        from adacov.drivers.base import DriverError
        from adacov.runtime.modes import MotorGuard

        self._install_signals()
        if not self._certificates_ok():
            return EXIT_HARDWARE
        base, light = self.build_drivers()
        self.guard = MotorGuard(base, odom_max_age_s=self.cfg.options.odom_max_age_s)
        try:
            self.guard.open()
            light.open()
        except (DriverError, OSError) as exc:
            print(f"hardware unavailable: {type(exc).__name__}: {exc}", file=sys.stderr)
            self._close_quietly(light, self.guard)
            return EXIT_HARDWARE
        try:
            return self._with_bus(light)
        finally:
            self._close_quietly(light, self.guard)

    def _certificates_ok(self) -> bool:
        """Check the TLS files before any port opens: a bad one is named, not a silent fleet."""
        from adacov.runtime.bus_security import check_certificates
        from adacov.runtime.pki import CertError
        from adacov.runtime.zenoh_bus import warn_if_insecure

        sec = self.cfg.bus.security
        if sec is None:
            warn_if_insecure(self.cfg.bus, self.cfg.robot_id)
            return True
        try:
            who = check_certificates(sec, cn=self.cfg.robot_id)
        except CertError as exc:
            print(f"certificate unusable: {exc}", file=sys.stderr)
            return False
        log.info("%s: mutual TLS as %s (%s), expires %s", who.cn, who.cn, who.role, who.not_after)
        return True

    def _with_bus(self, light: Any) -> int:
        from adacov.runtime.zenoh_bus import ZenohBus

        bus = ZenohBus(self.cfg.bus)
        try:
            bus.open()
        except Exception as exc:  # zenoh.ZError: bad endpoint, port in use
            print(f"network unavailable: zenoh: {exc}", file=sys.stderr)
            return EXIT_HARDWARE
        try:
            return self._with_robot(bus, light)
        finally:
            bus.close()

    def _with_robot(self, bus: Any, light: Any) -> int:
        from adacov.runtime.assembly import build_safety
        from adacov.runtime.commands import CommandValidator
        from adacov.runtime.daemon_loop import run_loop
        from adacov.runtime.messages import cmd_expr
        from adacov.runtime.robot import Robot

        cfg = self.cfg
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
            reading_max_age_s=cfg.options.odom_max_age_s,  # the same limit as the motor guard's
            odom_origin=cfg.odom_origin,
            deferred=True,  # the loop drains its peers: no zenoh thread takes the GIL per state
            safety=build_safety(cfg),
        )
        self.cmd_validator = CommandValidator(cfg.fleet)
        self.robot.open()
        bus.subscribe(cmd_expr(cfg.fleet), self._on_command)
        safety = threading.Thread(target=self._safety_worker, name="estop", daemon=True)
        safety.start()
        try:
            # start-up objects (numpy, zenoh, config) need no more collecting: keep them out of
            # the cyclic GC's generations so a full collection in the loop stays short
            gc.freeze()
            self.notifier.ready(self.status_text())
            log.info("%s ready: mode %s, fleet %s", cfg.robot_id, self.modes.mode, cfg.fleet)
            return run_loop(self)
        finally:
            self._shutdown()

    def _shutdown(self) -> None:
        """Stop the base first, then withdraw from the fleet; never raises."""
        self.notifier.stopping("stopping")
        self.stop_requested.set()
        self.estop_now.set()  # lets the safety thread return
        try:
            self.guard.inhibit()
            log.info("%s: base stopped (interlock latched)", self.cfg.robot_id)
        except Exception:
            log.exception("stopping the base failed (its own watchdog stops it)")
        try:  # a last state, so the fleet sees a deliberate halt rather than a silence
            self.robot.tick(drive=False, mode="stopped")
        except Exception as exc:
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

    def _install_signals(self) -> None:
        def on_signal(signum: int, frame: object) -> None:
            # only flags here: the loop wakes from its sleep, stops the base and shuts down
            self.stop_requested.set()
            self.stop_time = self.stop_time or time.monotonic()
            if self.guard is not None:
                self.guard.latch()

        signal.signal(signal.SIGTERM, on_signal)
        signal.signal(signal.SIGINT, on_signal)

    def _on_command(self, key: str, payload: bytes) -> None:
        """Zenoh callback: validate, queue; an estop also latches the interlock at once."""
        cmd = self.cmd_validator.validate(key, payload)
        if cmd is None or (cmd.target is not None and cmd.target != self.cfg.robot_id):
            return
        if cmd.command == "estop" and self.guard is not None:
            self.guard.latch()
            self.estop_now.set()
        self.commands.append(cmd)

    def _safety_worker(self) -> None:
        while True:
            self.estop_now.wait()
            self.estop_now.clear()
            if self.stop_requested.is_set():
                return
            try:
                self.guard.stop()
            except Exception:
                log.exception("estop: base.stop() failed; the loop stops it at its next tick")

    # -- helpers -----------------------------------------------------------------------------

    def status_text(self) -> str:
        text = f"{self.modes.mode}, {self.peer_count} peers"
        if self.holding and self.modes.drives:
            text += ", holding (every peer lost)"
        foreign = len(self.robot.validator.foreign) if self.robot is not None else 0
        if foreign:
            text += f", {foreign} ignored (foreign config fingerprint)"
        if self.modes.fault_reason:
            text += f" ({self.modes.fault_reason})"
        return text

    @staticmethod
    def _close_quietly(*drivers: Any) -> None:
        for d in drivers:
            try:
                d.close()
            except Exception:
                log.exception("closing %s failed", type(d).__name__)
