"""The fleet as an operator sees it: a pure model fed received states and liveliness events.

No bus, injected clocks: ``FleetView`` takes (receive time, key, payload) and (key, alive) events,
and ``snapshot()`` turns them into rows for the table (``tools/ops/table.py``) or JSON. The one
model behind ``adacov monitor``, ``adacov fleet``, the demo's view and trace and ``bench fleet``
(``tools/ops/observer.py`` attaches it to a bus). Ages and rates use the local receive time only
(docs/protocol.md), never the sender's stamp.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

from adacov.runtime.messages import StateMsg, robot_of
from adacov.runtime.validation import StateValidator

_UNBOUNDED = (-math.inf, -math.inf, math.inf, math.inf)


@dataclass
class RobotRow:
    """One robot's line of the monitor. ``status``: ok, stale (no state for ``stale_after_s``),
    lost (liveliness token gone), joining (token, no state yet), missing (expected, never seen)."""

    robot: str
    status: str
    mode: str | None = None
    pose: tuple[float, float, float] | None = None
    rho: float | None = None
    alpha: float | None = None
    neighbours: tuple[str, ...] = ()
    peers: int | None = None
    rate_hz: float = 0.0
    period_p50_ms: float | None = None
    period_p99_ms: float | None = None
    overruns: int | None = None
    missed: int | None = None
    age_s: float | None = None
    battery_v: float | None = None
    rejected: dict[str, int] = field(default_factory=dict)
    seq: int | None = None
    fingerprint: str | None = None
    stall: bool = False  # the base reports a wheel stall
    bumpers: int = 0
    intervention: str | None = None  # the safety layer acting now
    safety: dict[str, int] = field(default_factory=dict)  # interventions begun, by kind
    hold: str | None = None  # why the motors are held now (supervision)
    holds: dict[str, int] = field(default_factory=dict)  # hold episodes so far, by reason
    link: str = "up"  # the base's link
    shortfall: tuple[float, float] | None = None  # achieved (v, omega) limits, once found short
    quorum: int = 0  # peers needed before the first motion
    suspects: tuple[str, ...] = ()  # peers whose estimate this robot finds disagreeing


@dataclass
class FleetSnapshot:
    """Every robot ever seen plus the fleet line: ρ̄ (26), c_a (27), H (1) over robots not lost."""

    fleet: str
    time_s: float
    robots: list[RobotRow]
    rho_bar: float | None
    c_a: float | None
    H: float | None
    alive: int
    rejected: dict[str, int]
    foreign: dict[str, str]
    # robot -> the robots (not lost) that list it as a suspect: one bad estimate shows as a
    # robot suspected by several of its peers (runtime.suspects)
    suspected: dict[str, list[str]] = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(asdict(self), default=_json_default, allow_nan=False)


def _json_default(value: Any) -> Any:
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _finite(x: float | None) -> float | None:
    return x if x is not None and math.isfinite(x) else None


@dataclass
class _Track:
    msg: StateMsg | None = None
    recv_time: float | None = None
    token: bool | None = None  # None: no liveliness event seen for it yet
    recv_times: deque[float] = field(default_factory=lambda: deque(maxlen=200))


class FleetView:
    """Thread-safe: the bus's callbacks feed it, the display thread reads ``snapshot()``.

    ``params`` (a CoverageParams) tightens validation (m, region bounds, with ``fingerprint``) and
    enables the coverage cost H; without it H is None and ``m`` (else the first well-formed state)
    fixes the parameter count. ``keep`` records every valid state as (receive time, receive wall
    time from ``wall_clock``, StateMsg) in ``history``, for a run's trace or latencies.
    """

    def __init__(
        self,
        fleet: str,
        *,
        clock: Callable[[], float],
        stale_after_s: float = 1.0,
        rate_window_s: float = 2.0,
        params: Any = None,
        fingerprint: str | None = None,
        m: int | None = None,
        keep: bool = False,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.fleet = fleet
        self.clock, self.wall_clock = clock, wall_clock
        self.keep = keep
        self.history: list[tuple[float, float, StateMsg]] = []
        self.alive_changes: list[tuple[float, str, bool]] = []
        self.stale_after_s = stale_after_s
        self.rate_window_s = rate_window_s
        self.params = params
        self._fingerprint = fingerprint
        self._validator: StateValidator | None = None
        self._early_rejects: Counter[str] = Counter()
        if params is not None:
            self._validator = StateValidator(
                fleet, params.basis.m, params.region.bounds, fingerprint=fingerprint
            )
        elif m is not None:
            self._validator = StateValidator(fleet, m, _UNBOUNDED, fingerprint=None)
        self._tracks: dict[str, _Track] = {}
        self._lock = threading.Lock()

    def _validate(self, key: str, payload: bytes) -> StateMsg | None:
        if self._validator is not None:
            return self._validator.validate(key, payload)
        # m unknown: the first message that passes every check fixes it, so a malformed first
        # payload (a rogue publisher's, say) cannot lock out the real fleet
        try:
            m = len(json.loads(payload)["a_hat"])
        except (ValueError, TypeError, KeyError):
            self._early_rejects["json"] += 1
            return None
        trial = StateValidator(self.fleet, m, _UNBOUNDED, fingerprint=None)
        msg = trial.validate(key, payload)
        if msg is None:
            self._early_rejects.update(trial.rejected)
        else:
            self._validator = trial
        return msg

    def on_state(self, key: str, payload: bytes, recv_time: float | None = None) -> None:
        """A received state payload; a bad one is counted in ``snapshot().rejected``, not raised."""
        t = self.clock() if recv_time is None else recv_time
        with self._lock:
            msg = self._validate(key, payload)
            if msg is None:
                return
            track = self._tracks.setdefault(msg.robot, _Track())
            track.msg, track.recv_time = msg, t
            track.recv_times.append(t)
            if self.keep:
                self.history.append((t, self.wall_clock(), msg))

    def on_liveliness(self, key: str, alive: bool) -> None:
        """A liveliness token of ``adacov/<fleet>/alive/<robot>`` appeared or vanished."""
        robot = robot_of(key)
        with self._lock:
            self._tracks.setdefault(robot, _Track()).token = alive
            self.alive_changes.append((self.clock(), robot, alive))
            if not alive and self._validator is not None:
                self._validator.forget(robot)  # a restarted daemon counts seq from 0 again

    def expect(self, robots: Iterable[str]) -> None:
        """Robots of the fleet's roster: listed (as missing) even if they never show up."""
        with self._lock:
            for robot in robots:
                self._tracks.setdefault(robot, _Track())

    def robots(self) -> list[str]:
        with self._lock:
            return sorted(self._tracks)

    def alive_robots(self) -> list[str]:
        """Robots whose liveliness token is currently present."""
        with self._lock:
            return sorted(r for r, t in self._tracks.items() if t.token)

    def latest(self, robot: str) -> tuple[StateMsg | None, float | None, bool | None]:
        """(last state, its local receive time, token present) of ``robot``."""
        with self._lock:
            track = self._tracks.get(robot)
            if track is None:
                return None, None, None
            return track.msg, track.recv_time, track.token

    def tokens(self) -> dict[str, bool]:
        """Robot -> liveliness token present, for robots with a liveliness event."""
        with self._lock:
            return {r: t.token for r, t in self._tracks.items() if t.token is not None}

    def fresh(self, max_age_s: float = 1.0) -> dict[str, StateMsg]:
        """The newest state of every robot heard from within ``max_age_s``."""
        now = self.clock()
        with self._lock:
            return {
                r: t.msg
                for r, t in self._tracks.items()
                if t.msg is not None and t.recv_time is not None and now - t.recv_time <= max_age_s
            }

    def since(self, t0: float) -> list[tuple[float, float, StateMsg]]:
        """The kept states received at or after ``t0`` (needs ``keep``)."""
        with self._lock:
            return [s for s in self.history if s[0] >= t0]

    def _status(self, track: _Track, now: float) -> str:
        if track.token is False:
            return "lost"
        if track.msg is None or track.recv_time is None:
            return "joining" if track.token else "missing"
        return "stale" if now - track.recv_time > self.stale_after_s else "ok"

    def _row(self, robot: str, track: _Track, now: float) -> RobotRow:
        row = RobotRow(robot=robot, status=self._status(track, now))
        recent = [t for t in track.recv_times if now - t <= self.rate_window_s]
        if len(recent) >= 2 and recent[-1] > recent[0]:
            row.rate_hz = (len(recent) - 1) / (recent[-1] - recent[0])
        msg = track.msg
        if msg is None or track.recv_time is None:
            return row
        loop = msg.loop
        row.mode, row.pose, row.rho, row.alpha = msg.mode, msg.pose, msg.rho, msg.alpha
        row.neighbours, row.peers, row.seq = msg.neighbours, msg.peers, msg.seq
        row.period_p50_ms = loop.get("period_p50_ms")
        row.period_p99_ms = loop.get("period_p99_ms")
        row.overruns = int(loop["overruns"]) if "overruns" in loop else None
        row.missed = int(loop["missed"]) if "missed" in loop else None
        row.age_s = now - track.recv_time
        row.battery_v, row.rejected = msg.battery_v, dict(msg.rejected)
        row.fingerprint = msg.fingerprint
        row.stall, row.bumpers, row.intervention = msg.stall, msg.bumpers, msg.intervention
        row.safety = dict(msg.safety)
        row.hold, row.holds, row.link = msg.hold, dict(msg.holds), msg.link
        row.shortfall, row.quorum = msg.shortfall, msg.quorum
        row.suspects = msg.suspects
        return row

    def snapshot(self, now: float | None = None) -> FleetSnapshot:
        now = self.clock() if now is None else now
        with self._lock:
            rows = [self._row(r, t, now) for r, t in sorted(self._tracks.items())]
            active = [
                t.msg for t in self._tracks.values() if t.msg is not None and t.token is not False
            ]
            rejected = Counter(self._early_rejects)
            foreign: dict[str, str] = {}
            if self._validator is not None:
                rejected.update(self._validator.rejected)
                foreign = dict(self._validator.foreign)
        rho_bar, c_a, H = fleet_metrics(active, self.params)
        return FleetSnapshot(
            fleet=self.fleet,
            time_s=now,
            robots=rows,
            rho_bar=rho_bar,
            c_a=c_a,
            H=H,
            alive=sum(1 for r in rows if r.status == "ok"),
            rejected=dict(rejected),
            foreign=foreign,
            suspected=suspected_by(rows),
        )


def suspected_by(rows: list[RobotRow]) -> dict[str, list[str]]:
    """Each suspect and who suspects it, among the robots whose state is current (ok, stale)."""
    out: dict[str, list[str]] = {}
    for row in rows:
        if row.status in ("ok", "stale"):
            for suspect in row.suspects:
                out.setdefault(suspect, []).append(row.robot)
    return dict(sorted(out.items()))


def fleet_metrics(
    states: list[StateMsg], params: Any = None
) -> tuple[float | None, float | None, float | None]:
    """ρ̄ (26), c_a (27) and — with the coverage config — H (1) at the fleet's mean estimate."""
    if not states:
        return None, None, None
    import numpy as np

    from adacov.runtime.coverage.metrics import consensus_error, coverage_cost, rho_bar

    rb = _finite(float(rho_bar([s.rho for s in states])))
    lengths = {len(s.a_hat) for s in states}
    if len(lengths) != 1:
        return rb, None, None
    a_hats = np.array([s.a_hat for s in states], dtype=np.float64)
    c_a = _finite(float(consensus_error(a_hats)))
    if params is None or a_hats.shape[1] != params.basis.m:
        return rb, c_a, None
    positions = np.array([s.pose[:2] for s in states], dtype=np.float64)
    try:
        H = float(coverage_cost(params.region, positions, params.basis, a_hats.mean(axis=0)))
    except (ValueError, FloatingPointError, np.linalg.LinAlgError):
        return rb, c_a, None  # e.g. two robots on one spot: no partition, the monitor stays up
    return rb, c_a, _finite(H)
