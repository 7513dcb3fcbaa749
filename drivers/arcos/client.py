"""The ``arcos`` base driver: a Pioneer 3-AT (or an ARCOS emulator) over a pyserial URL.

A reader thread stamps each packet on arrival, integrates the wrap-safe odometry and keeps the
link alive; ``drive``/``read`` only take a lock. See ``ArcosBase`` for the safety behaviour.
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from adacov.drivers.arcos.handshake import Session, connect, limits_from_config
from adacov.drivers.arcos.link import Link
from adacov.drivers.arcos.odometry import WrapSafeOdometry, odometry_from_sip
from adacov.drivers.arcos.protocol import (
    SIP_TYPES,
    ArcosConfig,
    Cmd,
    Packet,
    PacketType,
    decode_config,
    decode_sip,
    encode_command,
)
from adacov.drivers.arcos.state import ArcosState
from adacov.drivers.base import BaseDriver, DriverError, DriverLinkLost, DriverTimeout, Odometry

KEEPALIVE_S = 0.2  # PULSE when nothing went out for this long (ARIA's limit is 500 ms)
READ_WAIT_S = 0.02  # reader thread's poll period
RECONNECT_FIRST_S = 0.2  # the first wait before a reconnect attempt (doubling up to the cap)
_STOP_BYTES = encode_command(Cmd.STOP)
_PULSE_BYTES = encode_command(Cmd.PULSE)


class ArcosBase(BaseDriver):
    """P3-AT base over ARCOS (docs/arcos.md). ``port`` is a pyserial URL.

    ``open`` returns once the first SIP is in (odometry is there for the first tick), or raises
    DriverTimeout after ``connect_timeout_s``.

    Keep-alive and dead-man: ``drive`` sends VEL and RVEL on every call. The reader thread sends
    PULSE whenever nothing went out for 200 ms, so ARCOS's watchdog never fires on an idle but
    healthy client; but a non-zero command not refreshed within ``command_timeout_s`` is replaced
    by STOP, so a hung control loop stops the robot instead of being kept alive by this thread.

    Link loss (an I/O error, a controller reset packet, or no packet for ``link_lost_after_s``):
    ``read``/``drive`` raise DriverLinkLost. With ``reconnect=True`` the reader thread reopens the
    port and repeats the handshake with backoff (0.2 s doubling to ``reconnect_backoff_max_s``,
    5 s); the first SIP of the new
    session re-bases the counters, so the pose continues. With ``reconnect=False`` call
    ``reconnect()``. Stamps use the injected ``clock``; I/O timeouts use ``time.monotonic``.

    Speeds are clamped to ``v_max_m_s``/``omega_max_rad_s`` and to the CONFIG working limits
    (``limits``). ``enable_motors`` sends ENABLE 1 after the handshake; ``switch_baud=False``
    keeps 9600 baud even when CONFIG allows HOSTBAUD (only real serial lines ever switch).
    """

    INJECTED = ("clock",)

    def __init__(
        self,
        *,
        port: str,
        baudrate: int = 9600,
        connect_timeout_s: float = 10.0,
        reconnect: bool = True,
        v_max_m_s: float = 0.75,
        omega_max_rad_s: float = 1.74,
        command_timeout_s: float = 0.5,
        link_lost_after_s: float = 2.0,
        reconnect_backoff_max_s: float = 5.0,
        enable_motors: bool = True,
        switch_baud: bool = True,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not port:
            raise ValueError("port must be a pyserial URL such as /dev/ttyUSB0 or socket://h:8101")
        for name, value in (("v_max_m_s", v_max_m_s),
                            ("omega_max_rad_s", omega_max_rad_s),
                            ("connect_timeout_s", connect_timeout_s),
                            ("command_timeout_s", command_timeout_s),
                            ("link_lost_after_s", link_lost_after_s),
                            ("reconnect_backoff_max_s", reconnect_backoff_max_s)):  # fmt: skip
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value}")
        self.port = port
        self.baudrate = baudrate
        self.connect_timeout_s = connect_timeout_s
        self.auto_reconnect = reconnect
        self._v_cfg = v_max_m_s
        self._omega_cfg = omega_max_rad_s
        self.v_max_m_s = v_max_m_s
        self.omega_max_rad_s = omega_max_rad_s
        self.command_timeout_s = command_timeout_s
        self.link_lost_after_s = link_lost_after_s
        self.reconnect_backoff_max_s = reconnect_backoff_max_s
        self.enable_motors = enable_motors
        self.switch_baud = switch_baud
        self._clock = clock
        self.status = ArcosState()  # what the reader thread keeps: session, link, SIP, sonar
        self._stop_event = threading.Event()
        self._thread: threading.Thread | None = None
        self._odom: WrapSafeOdometry | None = None
        self._first_sip = threading.Event()
        self._tx_lock = threading.Lock()  # makes the dead-man check and drive() mutually exclusive
        self._link_error: str | None = None
        self._last_tx = 0.0  # time.monotonic of the last write
        self._last_rx = 0.0
        self._cmd_at = 0.0  # time.monotonic of the last non-zero drive()
        self._moving = False
        self.limits: dict[str, Any] = {}
        self.stats: Counter[str] = Counter()

    # --- life cycle -------------------------------------------------------------------------
    def open(self) -> None:
        if self._is_open:
            return
        self._stop_event.clear()
        self._connect()
        self._is_open = True
        self._thread = threading.Thread(target=self._run, name=f"arcos:{self.port}", daemon=True)
        self._thread.start()
        # usable means odometry: a first tick must not find "no SIP yet" (a start-up race)
        if not self._first_sip.wait(self.connect_timeout_s):
            self.close()
            raise DriverTimeout(f"no SIP from {self.port!r} within {self.connect_timeout_s} s")

    def _connect(self) -> None:
        """Open the port and handshake; on failure leave nothing open and re-raise."""
        link = Link(self.port, self.baudrate, self._clock)
        link.open()
        try:
            session = connect(
                link, timeout_s=self.connect_timeout_s, stop=self._stop_event,
                switch_baud=self.switch_baud,
            )  # fmt: skip
            if self.enable_motors:
                link.write(encode_command(Cmd.ENABLE, 1))
        except BaseException:
            link.close()
            raise
        with self.status.lock:
            self._apply_session(link, session)

    def _apply_session(self, link: Link, session: Session) -> None:
        if self._odom is None or self._odom.factors != session.factors:
            self._odom = WrapSafeOdometry(session.factors)
        else:
            self._odom.rebase()
        self.status.link, self.status.session = link, session
        self._set_limits(session.config)
        self._link_error = None
        self._last_tx = self._last_rx = time.monotonic()
        self._moving = False

    def _set_limits(self, config: ArcosConfig | None) -> None:
        self.limits = limits_from_config(config)
        self.v_max_m_s = min(self._v_cfg, self.limits["v_max_m_s"])
        self.omega_max_rad_s = min(self._omega_cfg, self.limits["omega_max_rad_s"])

    def close(self) -> None:
        if not self._is_open:
            return
        self._is_open = False
        self._stop_event.set()
        if self._thread is not None:
            self._thread.join(timeout=self.connect_timeout_s + 2.0)
            self._thread = None
        link, self.status.link = self.status.link, None
        if link is None:
            return
        try:
            # docs/arcos.md §4.1 step 9: ENABLE 0, a cycle's pause, CLOSE 1
            link.write(_STOP_BYTES + encode_command(Cmd.ENABLE, 0))
            time.sleep(0.1)
            link.write(encode_command(Cmd.CLOSE, 1))
        except DriverLinkLost:
            self.stats["close_unsent"] += 1  # the robot is gone; its own watchdog stops it
        finally:
            link.close()

    def reconnect(self) -> None:
        """Reopen the link and handshake again now (for ``reconnect=False``); raises on failure."""
        if not self._is_open:
            raise DriverError("ArcosBase.reconnect() before open()")
        self._stop_event.set()
        if self._thread is not None:
            self._thread.join(timeout=self.connect_timeout_s + 2.0)
        self._stop_event.clear()
        self._drop_link("reconnect requested")
        self._connect()
        self.stats["reconnects"] += 1
        self._thread = threading.Thread(target=self._run, name=f"arcos:{self.port}", daemon=True)
        self._thread.start()

    # --- commands ---------------------------------------------------------------------------
    def drive(self, v_m_s: float, omega_rad_s: float) -> None:
        """VEL (mm/s) and RVEL (deg/s), clamped to the configured and the robot's limits."""
        if not (math.isfinite(v_m_s) and math.isfinite(omega_rad_s)):
            raise ValueError(f"non-finite drive command ({v_m_s}, {omega_rad_s})")
        v = max(-self.v_max_m_s, min(self.v_max_m_s, v_m_s))
        w = max(-self.omega_max_rad_s, min(self.omega_max_rad_s, omega_rad_s))
        vel = round(v * 1000.0)
        rvel = round(math.degrees(w))
        data = encode_command(Cmd.VEL, vel) + encode_command(Cmd.RVEL, rvel)
        self._send(data, moving=vel != 0 or rvel != 0)

    def stop(self) -> None:
        """STOP now; with the link down there is nothing to send it to (the firmware watchdog
        stops the robot), so a stop never raises out of a fault path: it is counted."""
        try:
            self._send(_STOP_BYTES, moving=False)
        except DriverLinkLost:
            self.stats["stop_unsent"] += 1

    def _send(self, data: bytes, *, moving: bool) -> None:
        link = self._require_link()
        with self._tx_lock:
            try:
                link.write(data)
            except DriverLinkLost as exc:
                self._drop_link(str(exc))
                raise
            now = time.monotonic()
            self._last_tx = now
            self._moving = moving
            if moving:
                self._cmd_at = now

    def _require_link(self) -> Link:
        if not self._is_open:
            raise DriverError("ArcosBase used before open()")
        link, error = self.status.link, self._link_error
        if link is None or error is not None:
            raise DriverLinkLost(f"ARCOS link {self.port!r} is down: {error}")
        return link

    # --- state ------------------------------------------------------------------------------
    def read(self) -> Odometry:
        """The newest SIP's odometry, stamped on arrival; its age is the caller's to judge.
        DriverLinkLost while the link is down, DriverTimeout before the first SIP."""
        self._require_link()
        latest = self.status.latest
        if latest is None:
            raise DriverTimeout(f"no SIP from {self.port!r} yet")
        return latest

    # --- reader thread ----------------------------------------------------------------------
    def _run(self) -> None:
        backoff = RECONNECT_FIRST_S
        while not self._stop_event.is_set():
            link = self.status.link
            if link is None or self._link_error is not None:
                if not self.auto_reconnect or self._stop_event.wait(backoff):
                    return
                backoff = min(backoff * 2.0, self.reconnect_backoff_max_s)
                self._try_reconnect()
                continue
            backoff = RECONNECT_FIRST_S
            try:
                for stamp, packet in link.read_packets(READ_WAIT_S):
                    self._on_packet(stamp, packet)
                self._housekeeping(link)
            except DriverLinkLost as exc:
                self._drop_link(str(exc))

    def _try_reconnect(self) -> None:
        try:
            self._connect()
        except DriverError as exc:
            self.stats["reconnect_failures"] += 1
            self._link_error = f"reconnecting: {exc}"
        else:
            self.stats["reconnects"] += 1

    def _housekeeping(self, link: Link) -> None:
        now = time.monotonic()
        if now - self._last_rx > self.link_lost_after_s:
            raise DriverLinkLost(f"no packet from {self.port!r} for {now - self._last_rx:.1f} s")
        with self._tx_lock:
            if self._moving and now - self._cmd_at > self.command_timeout_s:
                link.write(_STOP_BYTES)  # dead-man: the control loop stopped refreshing drive()
                self._moving = False
                self._last_tx = now
                self.stats["deadman_stops"] += 1
            elif now - self._last_tx > KEEPALIVE_S:
                link.write(_PULSE_BYTES)
                self._last_tx = now

    def _on_packet(self, stamp: float, packet: Packet) -> None:
        self._last_rx = time.monotonic()
        if packet.type in SIP_TYPES:
            self._on_sip(stamp, packet)
        elif packet.type == PacketType.CONFIG:
            self._on_config(packet)
        elif packet.type in (PacketType.RESET, PacketType.RESET_DATA):
            raise DriverLinkLost(f"ARCOS controller on {self.port!r} reset (packet {packet.type})")
        else:
            self.stats[f"ignored_{packet.type:#04x}"] += 1

    def _on_sip(self, stamp: float, packet: Packet) -> None:
        try:
            sip = decode_sip(packet.payload, packet.type)
        except ValueError:
            self.stats["bad_sip"] += 1
            return
        odom = self._odom
        if odom is None:
            return
        sonar = dict(self.status.sonar)
        odo = odometry_from_sip(stamp, sip, odom.update(sip), odom.factors, sonar)
        with self.status.lock:
            self.status.last_sip = sip
            self.status.sonar = sonar
            self.status.latest = odo
        self._first_sip.set()
        self.stats["sips"] += 1

    def _on_config(self, packet: Packet) -> None:
        try:
            config = decode_config(packet.payload)
        except ValueError:
            self.stats["bad_config"] += 1
            return
        session = self.status.session
        if session is not None:
            with self.status.lock:
                self.status.session = Session(session.name, session.robot_class, session.subclass,
                                        session.factors, config, session.baudrate)  # fmt: skip
                self._set_limits(config)

    def _drop_link(self, reason: str) -> None:
        with self.status.lock:
            link, self.status.link = self.status.link, None
            self._link_error = reason
        if link is not None:
            link.close()
            self.stats["links_lost"] += 1
