"""What a netlab run measured, from the states a recorder received (pure; unit-tested).

Each row of the issue's table: when every robot first saw all the others (``all_peers_s``),
from when on the fleet's ρ̄ stayed below the tolerance (``rho_settled_s``), ρ̄ and H at the end, and
how often each robot's peer count changed after it first saw everyone (the flapping), and in
what fraction of its states it held some peer on an old state (``peers_held``: the stalls the
hold rode out).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from adacov.runtime.messages import StateMsg
from adacov.tools.ops.view import fleet_metrics


@dataclass(frozen=True)
class Timeline:
    """Fleet-wide samples: at each state's arrival, the newest state of every robot so far."""

    times_s: list[float]
    latest: list[dict[str, StateMsg]]

    @classmethod
    def build(cls, states: Iterable[tuple[float, StateMsg]], t0: float, t1: float) -> Timeline:
        times: list[float] = []
        latest: list[dict[str, StateMsg]] = []
        now: dict[str, StateMsg] = {}
        for t, msg in sorted(states, key=lambda s: s[0]):
            if t < t0 or t > t1:
                continue
            now[msg.robot] = msg
            times.append(t - t0)
            latest.append(dict(now))
        return cls(times, latest)


def first_time(tl: Timeline, ok: Any) -> float | None:
    """The first sample time at which ``ok(latest)`` holds."""
    return next((t for t, snap in zip(tl.times_s, tl.latest, strict=True) if ok(snap)), None)


def settled_time(tl: Timeline, ok: Any) -> float | None:
    """The time from which ``ok`` held at every sample to the end (None: not at the end)."""
    start = None
    for t, snap in zip(tl.times_s, tl.latest, strict=True):
        start = (t if start is None else start) if ok(snap) else None
    return start


def all_see(robots: Sequence[str], peers: int) -> Any:
    """Every robot reports exactly ``peers`` (on one side of a partition: only its own side)."""
    return lambda snap: all(r in snap and snap[r].peers == peers for r in robots)


def rho_below(robots: Sequence[str], tol_m: float) -> Any:
    def ok(snap: dict[str, StateMsg]) -> bool:
        if not all(r in snap for r in robots):
            return False
        rb, _, _ = fleet_metrics([snap[r] for r in robots])
        return rb is not None and rb < tol_m

    return ok


def peer_flaps(
    states: Iterable[tuple[float, StateMsg]], robot: str, full: int, t0: float, t1: float
) -> tuple[int, float, float]:
    """(changes of ``robot``'s peer count after it first reached ``full``, the fraction of its
    states after that with fewer, seconds of that window)."""
    counts = [(t, m.peers) for t, m in states if m.robot == robot and t0 <= t <= t1]
    counts.sort()
    start = next((i for i, (_, p) in enumerate(counts) if p == full), None)
    if start is None:
        return 0, 1.0, 0.0
    window = counts[start:]
    changes = sum(1 for a, b in zip(window, window[1:], strict=False) if a[1] != b[1])
    short = sum(1 for _, p in window if p != full) / len(window)
    return changes, short, window[-1][0] - window[0][0]


def held_fraction(
    states: Iterable[tuple[float, StateMsg]], robot: str, t0: float, t1: float
) -> float:
    """The fraction of ``robot``'s states in [t0, t1] that held some peer on an old state."""
    mine = [m.peers_held for t, m in states if m.robot == robot and t0 <= t <= t1]
    return sum(1 for h in mine if h) / len(mine) if mine else 0.0


def table_row(
    states: list[tuple[float, StateMsg]],
    robots: Sequence[str],
    params: Any,
    t0: float,
    t1: float,
    tol_m: float = 0.01,
) -> dict[str, Any]:
    """One row of the issue's table for the robots ``robots`` over [t0, t1]."""
    tl = Timeline.build([s for s in states if s[1].robot in robots], t0, t1)
    full = len(robots) - 1
    end = tl.latest[-1] if tl.latest else {}
    rb, _, H = fleet_metrics([end[r] for r in robots if r in end], params)
    flaps = {r: peer_flaps(states, r, full, t0, t1) for r in robots}
    return {
        "all_peers_s": first_time(tl, all_see(robots, full)),
        "rho_settled_s": settled_time(tl, rho_below(robots, tol_m)),
        "end_rho_bar_m": rb,
        "end_H": H,
        "peer_changes": {r: f[0] for r, f in flaps.items()},
        "short_fraction": {r: round(f[1], 3) for r, f in flaps.items()},
        "changes_per_min": max((60.0 * f[0] / f[2] if f[2] > 0 else 0.0) for f in flaps.values()),
        "held_fraction": {r: round(held_fraction(states, r, t0, t1), 3) for r in robots},
    }
