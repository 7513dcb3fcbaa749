"""The emulated P3-AT's ARCOS server as a pure state machine: bytes in, bytes out, clock injected.

Follows the checklist of docs/arcos.md §11 and the server table of §4.2. No I/O and no threads: a
transport feeds ``receive()`` and calls ``step()`` by ``next_deadline()`` (emulator_server.py).
"""

from __future__ import annotations

import math
import random
import time
from collections import Counter, deque
from collections.abc import Callable

from adacov.drivers.arcos import payloads
from adacov.drivers.arcos import protocol as p
from adacov.drivers.arcos.emulator_commands import TICKS_MM, CommandHandlers
from adacov.drivers.arcos.emulator_motion import Motion, MotionLimits
from adacov.drivers.arcos.emulator_world import World
from adacov.drivers.arcos.odometry import compose, inverse

WAIT_SYNC, GOT_SYNC0, GOT_SYNC1, SYNCED, OPEN = (
    "wait_sync", "got_sync0", "got_sync1", "synced", "open"
)  # fmt: skip
#: handshake state -> the SYNC number it expects next (docs/arcos.md §4.2)
_EXPECTED_SYNC = {WAIT_SYNC: 0, GOT_SYNC0: 1, GOT_SYNC1: 2}
_NEXT_STATE = {0: GOT_SYNC0, 1: GOT_SYNC1, 2: SYNCED}
PARTIAL_TIMEOUT_S = 0.1  # ARIA's in-packet timeout (docs/arcos.md §3.1)
SONAR_COUNT = 16
NO_ECHO_MM = 5000  # what AMRISim reports for a sonar that sees nothing (docs/arcos.md §6)
#: what a server does with its odometry at OPEN: keep it (the emulator's default, a robot whose
#: power stayed on) or reset it to zero (as some servers do)
ODOMETRY_AT_OPEN = ("keep", "reset")


class ArcosEmulator(CommandHandlers):
    """A fake Pioneer 3-AT: handshake, SIPs every ``sip_period_s``, commands, watchdog, faults.

    Outgoing packets pass the fault injector: ``drop_rate`` and ``corrupt_rate`` (seeded),
    ``delay_s`` added latency, ``silent`` sends nothing. Counters in ``stats`` say what happened.
    """

    def __init__(
        self,
        *,
        clock: Callable[[], float] = time.monotonic,
        name: str = "adacov-emu",
        subclass: str = "p3at-sh",
        robot_class: str = "Pioneer",
        serial_number: str = "EMU",
        limits: MotionLimits | None = None,
        sip_period_s: float = 0.1,
        watchdog_s: float = 2.0,
        handshake_timeout_s: float = 5.0,
        sonar: bool = False,
        battery_v: float = 13.0,
        drop_rate: float = 0.0,
        corrupt_rate: float = 0.0,
        delay_s: float = 0.0,
        seed: int = 0,
        odometry_at_open: str = "keep",
        origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
        world: World | None = None,
        stall_at_s: float | None = None,
        stall_for_s: float = 1.0,
    ) -> None:
        if odometry_at_open not in ODOMETRY_AT_OPEN:
            raise ValueError(f"odometry_at_open must be one of {ODOMETRY_AT_OPEN}")
        self.conv = p.conv_factors(subclass)  # an unknown subclass would make ARIA hang up
        self.clock = clock
        self.identity = (name, robot_class, subclass)
        self.serial_number = serial_number
        self.sip_period_s = sip_period_s
        self.watchdog_s = watchdog_s
        self.handshake_timeout_s = handshake_timeout_s
        self.sonar_on_open = sonar
        self.battery_v = battery_v
        self.drop_rate, self.corrupt_rate, self.delay_s = drop_rate, corrupt_rate, delay_s
        self.silent = False
        self.stall_bumpers = 0  # STALL_BUMPERS bits to report (tests and bench work set them)
        self.motion = Motion(limits)
        self.odometry_at_open = odometry_at_open
        # the world pose of the odometry frame: where the robot stood at power-up, moved by SETO
        # and by a reset at OPEN, so the world pose stays continuous while odometry restarts
        self.origin = (float(origin[0]), float(origin[1]), float(origin[2]))
        # walls, other robots and sonar echoes (None: an open floor, sonar sees nothing)
        self.world = world
        if world is not None:
            self.motion.blocked = self._blocked
        # fault injection: the wheels jam (stall reported) from stall_at_s after the first OPEN
        self.stall_at_s, self.stall_for_s = stall_at_s, stall_for_s
        self._first_open: float | None = None
        self.stats: Counter[str] = Counter()
        self._rng = random.Random(seed)
        self._parser = p.PacketParser()
        self._out: deque[tuple[float, bytes]] = deque()
        self._t = clock()
        self._last_rx = self._last_packet = self._t
        self._watchdog_tripped = False
        self.state, self._state_since = WAIT_SYNC, self._t
        self._open_at, self._next_slot = self._t, 1
        self.sonar_on, self.encoder_mode = sonar, 0

    # -- session ------------------------------------------------------------------------------

    def reset(self) -> None:
        """A link reset: the session ends and half-received or queued bytes are forgotten.

        The odometry is kept, as on a robot whose power stays on.
        """
        self._advance(self.clock())
        self.close_session(self._t)
        self._parser = p.PacketParser()
        self._out.clear()
        self._last_packet = self._t
        self._watchdog_tripped = False

    @property
    def is_open(self) -> bool:
        return self.state == OPEN

    @property
    def next_sip_at(self) -> float | None:
        """The absolute time of the next SIP slot: open time + k · period, never accumulated."""
        if self.state != OPEN:
            return None
        return self._open_at + self._next_slot * self.sip_period_s

    def next_deadline(self) -> float | None:
        """When ``step()`` next has something to do (a SIP, a delayed packet, a timeout)."""
        times = [t for t in (self.next_sip_at,) if t is not None]
        if self._out:
            times.append(self._out[0][0])
        if self.state in (GOT_SYNC0, GOT_SYNC1, SYNCED):
            times.append(self._state_since + self.handshake_timeout_s)
        if self._parser.pending:
            times.append(self._last_rx + PARTIAL_TIMEOUT_S)
        return min(times) if times else None

    # -- the two entry points -----------------------------------------------------------------

    def receive(self, data: bytes) -> list[bytes]:
        """Feed bytes from the client; returns the packets to send now."""
        now = self.clock()
        self._advance(now)
        self._last_rx = now
        for packet in self._parser.feed(data):
            self._handle(packet, now)
        return self._release(now)

    def step(self) -> list[bytes]:
        """Advance to ``clock()``: integrate motion, emit a due SIP, run timeouts."""
        now = self.clock()
        self._advance(now)
        if self._parser.pending and now - self._last_rx >= PARTIAL_TIMEOUT_S:
            for packet in self._parser.drop_partial():
                self._handle(packet, now)
        pending = self.state in (GOT_SYNC0, GOT_SYNC1, SYNCED)
        if pending and now - self._state_since >= self.handshake_timeout_s:
            self.stats["handshake_timeouts"] += 1
            self.state, self._state_since = WAIT_SYNC, now
        if self.state == OPEN:
            # slot index from the absolute schedule; the epsilon absorbs float error at a slot
            due = math.floor((now - self._open_at) / self.sip_period_s + 1e-6)
            if due >= self._next_slot:
                self.stats["sips_missed"] += due - self._next_slot  # step() ran periods late
                self._next_slot = due + 1
                self._send_sip(now)
        return self._release(now)

    @property
    def bad_packets(self) -> int:
        return self._parser.bad_packets

    @property
    def skipped_bytes(self) -> int:
        return self._parser.skipped_bytes

    # -- internals ----------------------------------------------------------------------------

    def _advance(self, now: float) -> None:
        """Integrate the kinematics to ``now``, tripping the watchdog at its exact deadline."""
        if now <= self._t:
            return
        deadline = self._last_packet + self.watchdog_s
        if self.state == OPEN and not self._watchdog_tripped and deadline <= now:
            if deadline > self._t:
                self.motion.advance(deadline - self._t)
                self._t = deadline
            # docs/arcos.md §4.3: zero the velocity set-points, keep the motors enabled
            self.motion.stop()
            self._watchdog_tripped = True
            self.stats["watchdog_trips"] += 1
        self.motion.jammed = self._injected_stall(now)
        self.motion.advance(now - self._t)
        self._t = now

    def _handle(self, packet: p.Packet, now: float) -> None:
        self.stats["packets_in"] += 1
        self._last_packet = now
        self._watchdog_tripped = False
        try:
            cmd, arg = p.decode_command(packet)
        except ValueError:
            self.stats["malformed"] += 1
            return
        if self.state == OPEN:
            self.dispatch(cmd, arg, now)
        else:
            self._handshake(cmd, now)

    def _handshake(self, cmd: int, now: float) -> None:
        """SYNC0/1/2 in order; an out-of-order SYNC restarts at SYNC0 (real ARCOS, §4.2)."""
        if self.state == SYNCED:
            if cmd == p.Cmd.OPEN:
                self._open(now)
                return
            if cmd == p.Cmd.CLOSE:
                self.state, self._state_since = WAIT_SYNC, now
                return
        if cmd not in (0, 1, 2):
            self.stats["ignored_before_open"] += 1
            return
        if cmd == _EXPECTED_SYNC.get(self.state):
            self.state, self._state_since = _NEXT_STATE[cmd], now
            if cmd == 2:
                self._emit(p.encode_sync2_reply(*self.identity), now)
            else:
                self._emit(p.encode_packet(cmd), now)
            return
        self.stats["out_of_order_sync"] += 1
        if cmd == 0:  # a fresh SYNC0 restarts the handshake and is answered
            self.state, self._state_since = GOT_SYNC0, now
            self._emit(p.encode_packet(0), now)
        else:
            self.state, self._state_since = WAIT_SYNC, now

    @property
    def world_pose(self) -> tuple[float, float, float]:
        """Where the robot is in the world: ``origin`` composed with the odometry pose."""
        m = self.motion
        return compose(self.origin, (m.x_m, m.y_m, m.heading_rad))

    def set_odometry(self, x_m: float = 0.0, y_m: float = 0.0, heading_rad: float = 0.0) -> None:
        """SETO or a reset at OPEN: the odometry jumps, the robot (its world pose) does not."""
        self.origin = compose(self.world_pose, inverse((x_m, y_m, heading_rad)))
        self.motion.reset_odometry(x_m, y_m, heading_rad)

    def _blocked(self, old: tuple[float, float], new: tuple[float, float]) -> bool:
        assert self.world is not None
        o = self.origin
        a = compose(o, (old[0], old[1], 0.0))
        b = compose(o, (new[0], new[1], 0.0))
        return self.world.blocked((a[0], a[1]), (b[0], b[1]))

    def _injected_stall(self, now: float) -> bool:
        if self.stall_at_s is None or self._first_open is None:
            return False
        return 0.0 <= now - self._first_open - self.stall_at_s < self.stall_for_s

    def _open(self, now: float) -> None:
        if self._first_open is None:
            self._first_open = now
        if self.odometry_at_open == "reset":
            self.set_odometry()
        self.state, self._state_since = OPEN, now
        self._open_at, self._next_slot = now, 1
        self._watchdog_tripped = False
        self.stats["sessions"] += 1

    def close_session(self, now: float) -> None:
        """CLOSE: stop SIPs and the motors and wait for a new handshake (docs/arcos.md §4.2)."""
        self.motion.set_enabled(False)
        self.motion.v_m_s = self.motion.omega_rad_s = 0.0
        self.motion.estopped = False
        self.state, self._state_since = WAIT_SYNC, now
        self._open_at, self._next_slot = now, 1
        self.encoder_mode = 0
        self.sonar_on = self.sonar_on_open

    def _send_sip(self, now: float) -> None:
        self._emit(p.encode_sip(self.sip()), now)
        self.stats["sips_sent"] += 1
        if self.encoder_mode:
            per_m = TICKS_MM * 1000.0
            left, right = (
                _int32(round(w * per_m)) for w in (self.motion.left_m, self.motion.right_m)
            )
            self._emit(p.encode_encoder(p.EncoderCounts(left, right)), now)
            if self.encoder_mode == 1:
                self.encoder_mode = 0

    def sip(self) -> p.Sip:
        """The SIP for the current state, encoded as docs/arcos.md §10.3 says."""
        m, f = self.motion, self.conv
        v_mm_s = m.v_m_s * 1000.0
        wheel = m.omega_rad_s / f.diff  # mm/s each wheel adds or loses for the turn
        th = round(m.heading_rad / f.angle_rad)
        flags = (0x01 if m.enabled else 0) | (0x1E if self.sonar_on else 0)
        sonar: tuple[tuple[int, int], ...] = ()
        if self.sonar_on:
            no_echo = tuple((i, NO_ECHO_MM) for i in range(SONAR_COUNT))
            sonar = no_echo if self.world is None else self.world.sonar_mm(self.world_pose)
        # STALL_BUMPERS: bits 0 and 8 the wheels, bit 9 a front and bit 1 a rear bumper segment
        contact = {1: 0x0200, -1: 0x0002}.get(m.contact, 0)
        stall_bits = (0x0101 if m.stalled else 0) | contact | self.stall_bumpers
        battery = max(0, min(255, round(self.battery_v * 10)))
        return p.Sip(
            x=round(m.x_m * 1000.0 / f.dist_mm) % 0x8000,
            y=round(m.y_m * 1000.0 / f.dist_mm) % 0x8000,
            th=(th + 2048) % 4096 - 2048,
            lvel=_int16((v_mm_s - wheel) / f.vel_mm_s),
            rvel=_int16((v_mm_s + wheel) / f.vel_mm_s),
            battery=battery,
            stall_bumpers=stall_bits & 0xFFFF,
            flags=flags,
            sonar=sonar,
            battery_x10=battery,
            charge_state=0,
            rotvel=_int16(math.degrees(m.omega_rad_s) * 10.0),
            fault_flags=0,
            latvel=0,
            temperature=-128,
            state_of_charge=0,
            type=payloads.SIP_MOVING if m.moving else payloads.SIP_STOPPED,
        )

    def _emit(self, packet: bytes, now: float) -> None:
        """Queue one outgoing packet through the fault injector."""
        drop, corrupt = self._rng.random(), self._rng.random()
        if self.silent or drop < self.drop_rate:
            self.stats["dropped_out"] += 1
            return
        if corrupt < self.corrupt_rate:
            # flip bits of one byte after the count: the checksum is then always wrong
            buf = bytearray(packet)
            buf[self._rng.randrange(3, len(buf))] ^= self._rng.randrange(1, 256)
            packet = bytes(buf)
            self.stats["corrupted_out"] += 1
        self._out.append((now + self.delay_s, packet))

    def _release(self, now: float) -> list[bytes]:
        if self.silent:  # silence also swallows what the delay line still holds
            self.stats["dropped_out"] += len(self._out)
            self._out.clear()
        ready = []
        while self._out and self._out[0][0] <= now + 1e-12:
            ready.append(self._out.popleft()[1])
        return ready


def _int16(value: float) -> int:
    return max(-32768, min(32767, round(value)))


def _int32(value: int) -> int:
    return (value + 2**31) % 2**32 - 2**31


__all__ = ["GOT_SYNC0", "GOT_SYNC1", "OPEN", "SYNCED", "WAIT_SYNC", "ArcosEmulator"]
