"""The fixed-rate control loop's clock: absolute deadlines, skipped periods, timing statistics.

Deadline k is ``t0 + k * period_s`` on the monotonic clock, so sleeping late never accumulates
drift; when a tick is late by whole periods those periods are counted and skipped, never replayed.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Tick:
    """One scheduled tick (seconds on the scheduler's clock)."""

    index: int  # deadline number k since start()
    expected_s: float  # the deadline t0 + k * period
    actual_s: float  # when the tick actually began
    missed: int  # periods skipped just before this one

    @property
    def late_s(self) -> float:
        return self.actual_s - self.expected_s


def percentile(values: list[float], q: float) -> float:
    """Nearest-rank percentile (q in [0, 100]) of a non-empty list; NaN when empty."""
    if not values:
        return math.nan
    ordered = sorted(values)
    rank = max(1, math.ceil(q / 100.0 * len(ordered)))
    return ordered[rank - 1]


class Scheduler:
    """``wait()`` returns at the next deadline; ``done(tick)`` records the tick's compute time.

    An overrun is a tick whose compute time exceeded the period. ``stats()`` summarises the last
    ``window`` ticks for the state message's ``loop`` dict.
    """

    def __init__(
        self,
        period_s: float = 0.1,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], object] = time.sleep,
        window: int = 100,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        if not period_s > 0:
            raise ValueError("period_s must be > 0")
        self.period_s = period_s
        self.clock = clock
        self.sleep = sleep
        self.wall_clock = wall_clock
        self.t0: float | None = None
        self._next = 0
        self._last_actual: float | None = None
        self._periods: deque[float] = deque(maxlen=window)
        self._late: deque[float] = deque(maxlen=window)
        self._compute: deque[float] = deque(maxlen=window)
        self.ticks = 0
        self.missed = 0
        self.overruns = 0
        self.last_compute_s = 0.0

    def start(self, now: float | None = None, *, phase_s: float | None = None) -> None:
        """Anchor deadline 0 at ``now`` (default: the clock now); the first wait() is immediate.

        With ``phase_s`` deadline 0 is instead the first instant from now at which the wall
        clock reads ``phase_s`` past a whole multiple of the period: processes (or NTP-synced
        robots) given different phases tick, and publish, at different moments of the period.
        """
        now = self.clock() if now is None else now
        if phase_s is not None:
            now += (phase_s - self.wall_clock()) % self.period_s
        self.t0 = now
        self._next = 0
        self._last_actual = None

    def wait(self) -> Tick:
        """Sleep until the next deadline; if already past later ones, skip (and count) them."""
        if self.t0 is None:
            self.start()
        assert self.t0 is not None
        k = self._next
        deadline = self.t0 + k * self.period_s
        now = self.clock()
        if now < deadline:
            self.sleep(deadline - now)
            now = self.clock()
        missed = 0
        behind = int((now - deadline) // self.period_s)
        if behind > 0:  # run once for the newest deadline that has passed, never a burst
            missed = behind
            k += behind
            deadline = self.t0 + k * self.period_s
        self._next = k + 1
        self.missed += missed
        if self._last_actual is not None:
            self._periods.append(now - self._last_actual)
        self._last_actual = now
        self._late.append(now - deadline)
        self.ticks += 1
        return Tick(index=k, expected_s=deadline, actual_s=now, missed=missed)

    def done(self, tick: Tick) -> float:
        """Record the compute time of ``tick`` (from its start to now); returns it in seconds."""
        compute = self.clock() - tick.actual_s
        self.last_compute_s = compute
        self._compute.append(compute)
        if compute > self.period_s:
            self.overruns += 1
        return compute

    def stats(self) -> dict[str, float]:
        """Period p50/p99, lateness p99, compute (ms) over the window; overrun/missed counts."""
        periods = list(self._periods)
        p50 = percentile(periods, 50)
        return {
            "period_p50_ms": _ms(p50),
            "period_p99_ms": _ms(percentile(periods, 99)),
            "period_err_p99_ms": _ms(percentile([abs(p - self.period_s) for p in periods], 99)),
            "late_p99_ms": _ms(percentile(list(self._late), 99)),
            # this tick's own values: a listener pools them over a whole fleet and window
            "period_ms": _ms(periods[-1]) if periods else 0.0,
            "late_ms": _ms(self._late[-1]) if self._late else 0.0,
            "rate_hz": round(1.0 / p50, 3) if periods and p50 > 0 else 0.0,
            "overruns": float(self.overruns),
            "missed": float(self.missed),
            "compute_ms": _ms(sum(self._compute) / len(self._compute) if self._compute else 0.0),
            "compute_max_ms": _ms(max(self._compute, default=0.0)),
        }


def _ms(seconds: float) -> float:
    # NaN is not valid JSON for the receivers' validator: an empty window reports 0.
    return 0.0 if math.isnan(seconds) else round(seconds * 1000.0, 3)
