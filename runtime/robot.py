"""One robot: drivers + bus + the coverage tick, one call per period.

See docs/algorithm.md (the tick), docs/protocol.md (states) and docs/safety.md (stops).

Each ``tick()`` reads pose and light, takes the fresh peers' states (judged by *local* receive
time), runs ``coverage_tick``, drives the base (or stops it) and publishes its state. A driver
failure or a stale reading stops the base and raises ``RobotFault``; the daemon catches it.
"""

from __future__ import annotations

import contextlib
import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from adacov.drivers.base import (
    BaseDriver,
    DriverError,
    DriverLinkLost,
    LightSensor,
    Odometry,
    world_pose,
)
from adacov.runtime.bus import Bus, LatestSubscription, Subscription
from adacov.runtime.coverage.estimator import EstimatorState
from adacov.runtime.coverage.params import CoverageParams
from adacov.runtime.coverage.steering import saturate
from adacov.runtime.coverage.tick import CellCache, Peer, TickInput, TickResult, coverage_tick
from adacov.runtime.messages import (
    StateMsg,
    alive_expr,
    alive_key,
    encode_state,
    robot_of,
    state_expr,
    state_key,
)
from adacov.runtime.outgoing import tick_fields, with_bus_drops
from adacov.runtime.peers import PeerTable, peer_validator
from adacov.runtime.safety import SafetyLayer, Surroundings
from adacov.runtime.supervisor import Supervision
from adacov.runtime.suspects import DisagreementMonitor
from adacov.runtime.validation import DEFAULT_MAX_PAYLOAD_BYTES, DEFAULT_SEQ_WINDOW

Clock = Callable[[], float]


class RobotFault(RuntimeError):
    """The tick could not run safely (stale or failed driver, non-finite command); base stopped.

    ``reason`` is one of "odometry", "light", "link" (the base's link is down), "command".
    """

    def __init__(self, reason: str, message: str) -> None:
        self.reason = reason
        super().__init__(f"{reason}: {message}")


@dataclass(frozen=True, eq=False)
class TickReport:
    """What one tick did: the coverage result, the published message and the inputs used."""

    result: TickResult
    msg: StateMsg
    pose: tuple[float, float, float]  # region frame
    peers: dict[str, Peer]
    phi_meas: float | None
    odometry: Odometry
    drove: bool


class Robot:
    """Owns a base, a light sensor and a bus session; ``open()`` opens whichever is not yet open.

    Pose in the region frame = ``odom_origin`` composed with the base's odometry. Peers are
    used while fresh (``stale_after_s``) or, with a live token, held up to ``peer_hold_s``
    (runtime.peers.PeerTable); another coverage
    fingerprint is listed in ``validator.foreign``. A driver reading older than
    ``reading_max_age_s`` (default ``stale_after_s``) is a fault. ``deferred``: the newest
    state of each peer waits on the bus, stamped at arrival, until ``receive()`` (once per
    tick) instead of being validated on a bus thread. Disagreeing peers are in ``suspects``.
    """

    def __init__(
        self,
        *,
        robot_id: str,
        fleet: str,
        params: CoverageParams,
        base: BaseDriver,
        light: LightSensor,
        bus: Bus,
        clock: Clock,
        lux_per_unit: float = 1.0,
        stale_after_s: float = 1.0,
        odom_origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
        wall_clock: Clock = time.time,
        deferred: bool = False,
        reading_max_age_s: float | None = None,
        safety: SafetyLayer | None = None,
        max_payload_bytes: int = DEFAULT_MAX_PAYLOAD_BYTES,
        seq_window: int = DEFAULT_SEQ_WINDOW,
        suspect_after_s: float = 5.0,
        peer_hold_s: float | None = None,
    ) -> None:
        reading_max_age_s = stale_after_s if reading_max_age_s is None else reading_max_age_s
        if not (lux_per_unit > 0 and stale_after_s > 0 and reading_max_age_s > 0):
            raise ValueError("lux_per_unit, stale_after_s and reading_max_age_s must be > 0")
        self.robot_id, self.fleet, self.params = robot_id, fleet, params
        self.base, self.light, self.bus = base, light, bus
        self.clock, self.wall_clock = clock, wall_clock
        self.lux_per_unit = float(lux_per_unit)
        self.stale_after_s = float(stale_after_s)
        self.reading_max_age_s = float(reading_max_age_s)
        self.odom_origin = (float(odom_origin[0]), float(odom_origin[1]), float(odom_origin[2]))
        self.fingerprint = params.fingerprint()
        self.validator = peer_validator(
            fleet, params, self.fingerprint, max_payload_bytes, seq_window
        )
        self.disagreement = DisagreementMonitor(suspect_after_s, params.beta)
        self.state = EstimatorState.initial(params.basis.m, params.beta)
        self.cells = CellCache(params.region, params.basis)  # this robot's last cell
        self.parked = False
        self.theta_prev: float | None = None  # theta of the last moving tick (continuity)
        self.park_switches = 0  # parked <-> moving transitions (chattering shows here)
        self.seq = 0
        self.publish_errors = 0
        self.publish_lag_s = 0.0  # the last state's stamp to its put's return (wall clock)
        # last_command, command_sender, isolated: the daemon sets them (StateMsg fields)
        self.bus_status: dict[str, Any] = {}
        self.last_msg: StateMsg | None = None
        self.bad_light = 0
        self.peers = PeerTable(robot_id, self.validator, self.stale_after_s, clock, peer_hold_s)
        self._handles: list[Subscription] = []
        self._latest: LatestSubscription | None = None
        self._key = state_key(fleet, robot_id)
        self._encode = functools.partial(encode_state, fleet)
        self.deferred = deferred
        self.safety = safety  # limits the coverage command (runtime/safety.py); None: off
        self.intervention: str | None = None

    # -- life cycle -------------------------------------------------------------------------
    def open(self) -> None:
        for dev in (self.base, self.light):
            if not dev.is_open:
                dev.open()
        self.bus.open()
        expr = state_expr(self.fleet)
        if self.deferred:
            self._latest = self.bus.subscribe_latest(expr, self.peers.on_state, clock=self.clock)
            states: Subscription = self._latest
        else:
            states = self.bus.subscribe(expr, self.peers.on_state)
        self._handles = [
            states,
            self.bus.watch_liveliness(alive_expr(self.fleet), self._on_alive),
            self.bus.declare_token(alive_key(self.fleet, self.robot_id)),
        ]

    def close(self) -> None:
        """Stop the base first, withdraw subscriptions and token, close drivers. Idempotent."""
        try:
            if self.base.is_open:
                self.base.stop()
        finally:
            for h in self._handles:
                h.undeclare()
            self._handles = []
            self.base.close()
            self.light.close()
            self.bus.close()

    def __enter__(self) -> Robot:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- peers ----------------------------------------------------------------------------
    @property
    def peers_seen(self) -> bool:
        """Whether any peer's state was ever accepted."""
        return self.peers.peers_seen

    @property
    def dropped_gone(self) -> int:
        """Valid states dropped because their sender's liveliness token had gone."""
        return self.peers.dropped_gone

    @property
    def peers_held(self) -> int:
        """Of the last ``fresh_peers()``, how many are kept on a state older than
        ``stale_after_s`` because their liveliness token lives."""
        return self.peers.held

    def _on_alive(self, key: str, alive: bool) -> None:
        robot = robot_of(key)
        self.peers.on_alive(robot, alive)
        if self._latest is not None and robot != self.robot_id:
            # a live peer's key always has its slot: a flood on made-up keys cannot push it out
            pin = self._latest.slots.pin if alive else self._latest.slots.unpin
            pin(state_key(self.fleet, robot))

    def receive(self) -> int:
        """With ``deferred``: validate the newest state of each peer held since the last call,
        on this thread (judged by when it arrived). Returns how many were handled."""
        return self.bus.dispatch() if self.deferred else 0

    def fresh_peers(self) -> dict[str, Peer]:
        """Peers whose newest state arrived within ``stale_after_s`` of now (local clock)."""
        return self.peers.fresh()

    def peer_states(self) -> dict[str, StateMsg]:
        """The newest accepted state of every peer currently held (fresh or not yet dropped)."""
        return self.peers.states()

    # -- the tick -----------------------------------------------------------------------------
    def _halt(self) -> None:
        # already failing: the original error is the one to report
        with contextlib.suppress(Exception):
            self.base.stop()

    def _fault(self, reason: str, message: str, cause: BaseException | None = None) -> RobotFault:
        self._halt()
        fault = RobotFault(reason, message)
        fault.__cause__ = cause
        return fault

    def _read(self, now: float) -> tuple[Odometry, float | None]:
        try:
            odo = self.base.read()
        except DriverLinkLost as exc:
            raise self._fault("link", str(exc), exc) from exc
        except DriverError as exc:
            raise self._fault("odometry", str(exc), exc) from exc
        if now - odo.stamp_s > self.reading_max_age_s:
            raise self._fault("odometry", f"odometry is {now - odo.stamp_s:.2f} s old")
        try:
            reading = self.light.read()
        except DriverError as exc:
            raise self._fault("light", str(exc), exc) from exc
        if now - reading.stamp_s > self.reading_max_age_s:
            raise self._fault("light", f"light reading is {now - reading.stamp_s:.2f} s old")
        phi: float | None = reading.lux / self.lux_per_unit
        if not (math.isfinite(reading.lux) and reading.lux >= 0):
            self.bad_light += 1  # w = 0 this tick: the estimator does not learn from it
            phi = None
        return odo, phi

    def pose(self, odo: Odometry) -> tuple[float, float, float]:
        """Odometry composed with ``odom_origin``: the pose in the region frame."""
        return world_pose(self.odom_origin, odo)

    def tick(
        self,
        *,
        drive: bool = True,
        mode: str = "running",
        loop_stats: dict[str, float] | None = None,
        peers: dict[str, Peer] | None = None,
        supervision: Supervision | None = None,
    ) -> TickReport:
        """One control period. Raises RobotFault (base stopped) when it must not drive.

        ``peers`` is this period's ``fresh_peers()`` when the caller already took it (the daemon
        decides the peer-loss hold from it), so the peer table is scanned once per period.
        ``supervision`` goes into the state message as it is.
        """
        try:
            return self._tick(drive, mode, loop_stats, peers, supervision)
        except RobotFault:
            raise
        except Exception:
            self._halt()  # docs/safety.md: any exception in a tick stops the motors
            raise

    def _tick(
        self,
        drive: bool,
        mode: str,
        loop_stats: dict[str, float] | None,
        peers: dict[str, Peer] | None,
        supervision: Supervision | None,
    ) -> TickReport:
        now = self.clock()
        odo, phi = self._read(now)
        x, y, heading = self.pose(odo)
        if peers is None:
            peers = self.fresh_peers()
        inp = TickInput(x, y, heading, phi, peers, self.parked, self.theta_prev)
        result = coverage_tick(self.params, self.state, inp, self.cells)
        st = result.steering
        if not (math.isfinite(st.u) and math.isfinite(st.omega)):
            raise self._fault("command", f"non-finite command ({st.u}, {st.omega})")
        self.park_switches += st.parked != self.parked
        self.state, self.parked = result.state, st.parked
        self.theta_prev = None if st.parked else st.theta
        if self.disagreement.due(now):  # every SAMPLE_PERIOD_S: no dict of estimates between
            estimates = {r: p.a_hat for r, p in peers.items()}
            self.disagreement.update(now, result.state.a_hat, estimates)
        u, omega = self._safe(*self.command(st.u, st.omega), odo, (x, y, heading), peers, now)
        if drive and (u or omega or self.intervention is None):
            self.base.drive(u, omega)
        else:
            self.base.stop()
        command = (u, omega) if drive else (0.0, 0.0)
        pose = (x, y, heading)
        msg = self._message(result, pose, command, phi, odo, peers, mode, loop_stats, supervision)
        self._publish(msg)
        return TickReport(result, msg, (x, y, heading), peers, phi, odo, drive)

    def command(self, u: float, omega: float) -> tuple[float, float]:
        """The law's command saturated to the base's limits too (its CONFIG, what it achieves),
        by one factor so the curvature is kept; the law already applied ``coverage.limits``,
        so the result is saturated to the minimum of both (one scale factor composes)."""
        return saturate(u, omega, self.base.v_max_m_s, self.base.omega_max_rad_s)

    def _publish(self, msg: StateMsg) -> None:
        self.last_msg = msg
        try:
            self.bus.publish(self._key, msg, self._encode)
        except Exception:  # a lost network must not stop the loop; peers-lost handling does that
            self.publish_errors += 1
        self.publish_lag_s = self.wall_clock() - msg.stamp_s  # its encoding and the bus's put

    def publish_held(
        self, *, mode: str, supervision: Supervision, loop_stats: dict[str, float] | None = None
    ) -> bool:
        """A tick that could not read its drivers still tells the fleet: the last state again,
        stopped, with this mode and supervision. False before any state was published."""
        last = self.last_msg
        if last is None:
            return False
        self.seq += 1
        msg = replace(
            last, seq=self.seq, stamp_s=self.wall_clock(), velocity=(0.0, 0.0), mode=mode,
            loop=dict(loop_stats or last.loop), **vars(supervision),
        )  # fmt: skip
        self._publish(msg)
        return True

    def _safe(
        self,
        u: float,
        omega: float,
        odo: Odometry,
        pose: tuple[float, float, float],
        peers: dict[str, Peer],
        now: float,
    ) -> tuple[float, float]:
        """The coverage command through the safety layer (unchanged without one)."""
        if self.safety is None:
            return u, omega
        ahead, doubt = self.peers.positions_ahead(peers, now, self.params.dt, self.params.v_max_m_s)
        around = Surroundings.of(pose, ahead, odo, doubt)
        verdict = self.safety.apply(u, omega, around, now)
        self.intervention = verdict.intervention
        return verdict.v_m_s, verdict.omega_rad_s

    def _message(
        self,
        result: TickResult,
        pose: tuple[float, float, float],
        command: tuple[float, float],
        phi: float | None,
        odo: Odometry,
        peers: dict[str, Peer],
        mode: str,
        loop_stats: dict[str, float] | None,
        supervision: Supervision | None,
    ) -> StateMsg:
        self.seq += 1
        # the callbacks count rejections concurrently: peers.rejected() copies under their lock
        rejected = with_bus_drops(self.peers.rejected(), self._latest)
        return StateMsg(
            robot=self.robot_id,
            seq=self.seq,
            stamp_s=self.wall_clock(),
            mode=mode,
            fingerprint=self.fingerprint,
            loop=dict(loop_stats or {}),
            rejected=rejected,
            peers=len(peers),
            peers_held=min(self.peers_held, len(peers)),
            intervention=self.intervention,
            safety=dict(self.safety.counts) if self.safety is not None else {},
            suspects=self.disagreement.suspects,
            **tick_fields(result, pose, command, phi, odo),
            **({} if supervision is None else vars(supervision)),
            **self.bus_status,
        )
