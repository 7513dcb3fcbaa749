"""The scheduler against a fake clock: absolute deadlines, skipped periods, statistics."""

from __future__ import annotations

import pytest

from adacov.runtime.loop import Scheduler, percentile


class FakeClock:
    """A clock that only moves when the scheduler sleeps or the test says so."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        assert dt >= 0
        self.sleeps.append(dt)
        self.t += dt


def make(period: float = 0.1) -> tuple[Scheduler, FakeClock]:
    clock = FakeClock()
    return Scheduler(period, clock=clock, sleep=clock.sleep), clock


def test_deadlines_are_absolute_no_drift() -> None:
    sched, clock = make()
    sched.start()
    for k in range(1000):
        tick = sched.wait()
        assert tick.index == k
        assert tick.expected_s == pytest.approx(100.0 + 0.1 * k, abs=1e-9)
        # each tick takes a jittery 1-9 ms of compute: the next deadline does not move
        clock.t += 0.001 + 0.008 * ((k * 7919) % 10) / 10
        sched.done(tick)
    # after 1000 ticks the loop is still on the grid: no accumulated drift
    assert sched.wait().expected_s == pytest.approx(100.0 + 100.0, abs=1e-9)
    assert sched.missed == 0 and sched.overruns == 0


def test_late_tick_skips_missed_periods_without_a_burst() -> None:
    sched, clock = make()
    sched.start()
    tick = sched.wait()
    clock.t += 0.35  # a 350 ms stall: deadlines 1, 2 and 3 have passed
    sched.done(tick)
    late = sched.wait()
    assert late.missed == 2  # deadlines 1 and 2 skipped; runs once for deadline 3
    assert late.index == 3 and late.expected_s == pytest.approx(100.3)
    assert late.late_s == pytest.approx(0.05)
    nxt = sched.wait()  # the next one sleeps to deadline 4, not immediately
    assert nxt.index == 4 and nxt.actual_s == pytest.approx(100.4)
    assert clock.sleeps[-1] == pytest.approx(0.05)
    assert sched.missed == 2 and sched.overruns == 1


def test_slightly_late_tick_is_not_missed() -> None:
    sched, clock = make()
    sched.start()
    t0 = sched.wait()
    clock.t += 0.15
    sched.done(t0)
    t1 = sched.wait()
    assert t1.missed == 0 and t1.index == 1 and t1.late_s == pytest.approx(0.05)


def test_stats_report_period_percentiles_and_compute() -> None:
    sched, clock = make()
    sched.start()
    for k in range(200):
        tick = sched.wait()
        clock.t += 0.002
        if k == 150:
            clock.t += 0.12  # one overrun of one period (deadline 151 is late, not missed)
        sched.done(tick)
    stats = sched.stats()
    assert stats["period_p50_ms"] == pytest.approx(100.0, abs=1e-6)
    # the late tick makes one 122 ms period and the next one 78 ms (back on the grid): the 99th
    # of 100 sorted periods is still 100 ms, but both count as a 22 ms period error
    assert stats["period_p99_ms"] == pytest.approx(100.0, abs=1e-6)
    assert stats["period_err_p99_ms"] == pytest.approx(22.0, abs=1e-6)
    assert stats["rate_hz"] == pytest.approx(10.0)
    assert stats["overruns"] == 1 and stats["missed"] == 0
    assert stats["compute_max_ms"] == pytest.approx(122.0, abs=1e-6)
    # this tick's own period and lateness (the last tick was on the grid again)
    assert stats["period_ms"] == pytest.approx(100.0, abs=1e-6) and stats["late_ms"] == 0.0
    # window of 100: the mean compute covers ticks 100..199 (one of 122 ms, the rest 2 ms)
    assert stats["compute_ms"] == pytest.approx((99 * 2 + 122) / 100, abs=1e-6)


def test_empty_stats_are_json_safe() -> None:
    sched, _ = make()
    stats = sched.stats()
    assert all(v == 0.0 for v in stats.values())


def test_percentile_nearest_rank() -> None:
    assert percentile([5.0, 1.0, 3.0, 2.0, 4.0], 50) == 3.0
    assert percentile(list(map(float, range(1, 101))), 99) == 99.0
    assert percentile([7.0], 99) == 7.0


def test_bad_period_rejected() -> None:
    with pytest.raises(ValueError):
        Scheduler(0.0)


def test_stats_carry_this_ticks_own_period_and_lateness() -> None:
    sched, clock = make()
    sched.start()
    sched.done(sched.wait())
    clock.t += 0.12  # a 120 ms tick: the next wake is 20 ms after deadline 1
    sched.wait()
    stats = sched.stats()
    assert stats["period_ms"] == pytest.approx(120.0, abs=1e-6)
    assert stats["late_ms"] == pytest.approx(20.0, abs=1e-6)


def test_phase_places_the_deadlines_on_the_wall_clock() -> None:
    sched, clock = make()
    wall = {"t": 1_765_000_000.437}  # the wall clock reads .437 s when the loop starts
    sched.wall_clock = lambda: wall["t"] + (clock.t - 100.0)
    sched.start(phase_s=0.025)
    tick = sched.wait()
    # the first deadline is the next wall-clock instant .x25: 88 ms later (.525)
    assert tick.expected_s == pytest.approx(100.0 + 0.088, abs=1e-6)  # (1.8e9 s: 2e-7 steps)
    assert (wall["t"] + tick.actual_s - 100.0) % 0.1 == pytest.approx(0.025, abs=1e-6)
    ticks = [sched.wait() for _ in range(3)]
    assert [t.expected_s - tick.expected_s for t in ticks] == pytest.approx([0.1, 0.2, 0.3])
