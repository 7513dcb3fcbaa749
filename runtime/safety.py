"""The safety layer under the coverage law (docs/safety.md): limits the command of (16).

In order: a stall or a bumper stops the drive (then an optional back-off), a geofence at the
region plus a margin allows only motion back inside, sonar echoes in the direction of travel
slow and stop, and peers closer than a slow-down distance scale v down to zero at the safe
distance (motion away from them stays free; turning is never limited). Pure: no I/O, no clock.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from shapely import Point, Polygon

from adacov.drivers.base import Odometry, wrap_angle

#: the bumper bits of ARCOS STALL_BUMPERS (docs/arcos.md §10): front 9-15, rear 1-7
FRONT_BUMPERS, REAR_BUMPERS = 0xFE00, 0x00FE
#: interventions of one contact with something, counted once per contact
EPISODE_KINDS = frozenset(("stall", "bumper", "backoff"))
#: P3-AT sonar axes (deg, docs/arcos.md §9), transducers 0-15
SONAR_AXES_DEG = (90, 50, 30, 10, -10, -30, -50, -90, -90, -130, -150, -170, 170, 150, 130, 90)


@dataclass(frozen=True)
class SafetyParams:
    """``safety:`` of a robot's config (docs/operations.md); distances are centre to centre for
    peers, from the transducer for sonar, and of the robot's centre for the geofence."""

    separation: bool = True
    separation_safe_m: float = 0.9  # no motion toward a peer this close
    separation_slow_m: float = 1.2  # v scales down linearly from here to the safe distance
    brake_m_s2: float = 0.6  # the base's braking: distances shrink by the stopping distance
    sonar: bool = True
    sonar_stop_m: float = 0.2  # an echo this close in the direction of travel: v = 0
    sonar_slow_m: float = 0.5
    sonar_cone_rad: float = 0.6  # transducers within this of the direction of travel count
    geofence: bool = True
    geofence_margin_m: float = 0.3
    stall: bool = True  # a stall or bumper flag stops the drive
    backoff_m: float = 0.1  # then back off this far (0: just stop)
    backoff_v_m_s: float = 0.1
    backoff_timeout_s: float = 3.0


@dataclass(frozen=True)
class Surroundings:
    """What the layer judges a command by, in the region frame."""

    pose: tuple[float, float, float]
    peers: Sequence[tuple[float, float]] = ()  # where the peers are now (extrapolated)
    speed_m_s: float = 0.0  # the base's measured forward speed
    sonar_m: Mapping[int, float] | None = None
    stall: bool = False
    bumpers: int = 0
    # per peer (in the order of ``peers``; missing: 0): how far from that point it may be, for
    # a peer whose last state is old (runtime.peers.PeerTable.positions_ahead)
    peer_doubt_m: Sequence[float] = ()

    @classmethod
    def of(
        cls,
        pose: tuple[float, float, float],
        peers: Sequence[tuple[float, float]],
        odo: Odometry,
        doubt_m: Sequence[float] = (),
    ) -> Surroundings:
        """The surroundings a base's odometry reports (sonar ranges in mm in ``extra``)."""
        sonar = odo.extra.get("sonar_mm")
        sonar_m = {i: r / 1000.0 for i, r in sonar.items()} if isinstance(sonar, dict) else None
        return cls(pose, peers, odo.v_m_s, sonar_m, odo.stall, odo.bumpers, doubt_m)


@dataclass(frozen=True)
class Verdict:
    v_m_s: float
    omega_rad_s: float
    intervention: str | None  # None: the command went through unchanged


def _ramp(distance: float, stop: float, slow: float) -> float:
    """1 at ``slow`` and beyond, 0 at ``stop`` and closer, linear in between."""
    return min(1.0, max(0.0, (distance - stop) / (slow - stop)))


def separation_scale(p: SafetyParams, s: Surroundings, direction: int) -> float:
    """Factor on v from the peers in front of the direction of travel (+1 forward, -1 back)."""
    x, y, psi = s.pose
    tx, ty = direction * math.cos(psi), direction * math.sin(psi)
    stopping = s.speed_m_s**2 / (2.0 * p.brake_m_s2)  # the distance still covered braking now
    scale = 1.0
    for i, (px, py) in enumerate(s.peers):
        d = math.hypot(px - x, py - y)
        doubt = s.peer_doubt_m[i] if i < len(s.peer_doubt_m) else 0.0
        if d <= doubt:
            return 0.0  # on top of us, or it may be anywhere around us: no direction is away
        if (tx * (px - x) + ty * (py - y)) > 0.0:  # moving toward it
            gap = d - doubt - stopping  # to the nearest point it may be at
            scale = min(scale, _ramp(gap, p.separation_safe_m, p.separation_slow_m))
    return scale


def sonar_scale(p: SafetyParams, sonar_m: Mapping[int, float], direction: int) -> float:
    """Factor on v from the nearest echo within the cone around the direction of travel."""
    ahead = 0.0 if direction > 0 else math.pi
    near = math.inf
    for i, r in sonar_m.items():
        if 0 <= i < len(SONAR_AXES_DEG):
            off = math.radians(SONAR_AXES_DEG[i]) - ahead
            if abs(wrap_angle(off)) <= p.sonar_cone_rad:
                near = min(near, r)
    return _ramp(near, p.sonar_stop_m, p.sonar_slow_m)


class SafetyLayer:
    """Applies SafetyParams each tick; ``counts`` how many times each intervention began."""

    def __init__(self, params: SafetyParams, region: Sequence[Sequence[float]]) -> None:
        self.params = params
        self._fence = Polygon(region).buffer(params.geofence_margin_m)
        self._region = Polygon(region)
        self.counts: Counter[str] = Counter()
        self._last: str | None = None
        self._last_v = 0.0
        # back-off in progress: (start x, start y, direction, start time)
        self._backoff: tuple[float, float, int, float] | None = None
        # the kinds already counted in this contact: it ends when the robot is free again (the
        # back-off done or given up; without one, the first tick without a flag)
        self._episode: set[str] = set()

    def apply(self, v: float, omega: float, s: Surroundings, now: float) -> Verdict:
        verdict = self._judge(v, omega, s, now)
        kind = verdict.intervention
        if kind is not None and kind != self._last and kind not in self._episode:
            self.counts[kind] += 1
            if kind in EPISODE_KINDS:  # one contact is one stall, however the flag flickers
                self._episode.add(kind)
        self._last = kind
        self._last_v = verdict.v_m_s if verdict.v_m_s else self._last_v
        return verdict

    def _judge(self, v: float, omega: float, s: Surroundings, now: float) -> Verdict:
        p = self.params
        if p.stall and (s.stall or s.bumpers):
            return self._stopped(s, now)
        if self._backoff is not None:
            backing = self._backing_off(s, now)
            if backing is not None:
                return backing
        self._episode.clear()
        if p.geofence and v and not self._inside(s, v):
            return Verdict(0.0, omega, "geofence")
        return self._scaled(v, omega, s)

    def _stopped(self, s: Surroundings, now: float) -> Verdict:
        """STOP; arm the back-off once per contact (it is retried while the flag flickers, and
        measured from where and when the contact began)."""
        kind = "bumper" if s.bumpers else "stall"
        if self._backoff is None and self.params.backoff_m > 0 and not self._episode:
            if s.bumpers & FRONT_BUMPERS or (not s.bumpers & REAR_BUMPERS and self._last_v > 0):
                direction = -1
            else:
                direction = 1
            self._backoff = (s.pose[0], s.pose[1], direction, now)
        return Verdict(0.0, 0.0, kind)

    def _backing_off(self, s: Surroundings, now: float) -> Verdict | None:
        assert self._backoff is not None
        x0, y0, direction, t0 = self._backoff
        gone = math.hypot(s.pose[0] - x0, s.pose[1] - y0)
        if gone >= self.params.backoff_m or now - t0 > self.params.backoff_timeout_s:
            self._backoff = None
            return None
        v = direction * self.params.backoff_v_m_s
        if self.params.sonar and s.sonar_m and sonar_scale(self.params, s.sonar_m, direction) <= 0:
            return Verdict(0.0, 0.0, "backoff")  # something right behind: wait
        return Verdict(v, 0.0, "backoff")

    def _inside(self, s: Surroundings, v: float) -> bool:
        """Inside the fence, or outside but moving toward the region."""
        x, y, psi = s.pose
        if self._fence.contains(Point(x, y)):
            return True
        near = self._region.exterior.interpolate(self._region.exterior.project(Point(x, y)))
        toward = math.cos(psi) * (float(near.x) - x) + math.sin(psi) * (float(near.y) - y)
        return math.copysign(1.0, v) * toward > 0

    def _scaled(self, v: float, omega: float, s: Surroundings) -> Verdict:
        p = self.params
        if not v:
            return Verdict(v, omega, None)
        direction = 1 if v > 0 else -1
        sonar = sonar_scale(p, s.sonar_m, direction) if p.sonar and s.sonar_m else 1.0
        peers = separation_scale(p, s, direction) if p.separation and s.peers else 1.0
        if min(sonar, peers) >= 1.0:
            return Verdict(v, omega, None)
        kind = "sonar" if sonar < peers else "separation"
        return Verdict(v * min(sonar, peers), omega, kind)
