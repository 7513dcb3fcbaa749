"""``adacov bench``: the JSON keys of a quick run, the reference rule, missing sections."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon

from adacov.tools.bench import command as bench
from adacov.tools.cli import main


def test_reference_centroid_of_a_flat_density_is_the_polygon_centroid() -> None:
    cell = np.array([[0.1, 0.0], [0.9, 0.2], [1.0, 0.7], [0.4, 1.0], [0.0, 0.6]])
    means = np.array([[0.5, 0.5]])
    c = bench._reference_centroid(cell, means, 1e8, np.array([1.0]))
    ref = Polygon(cell).centroid
    assert c == pytest.approx((ref.x, ref.y), abs=1e-9)


def test_quick_core_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bench.json"
    assert main(["bench", "core", "--quick", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert set(data["tick_ms"]) == {"4", "20", "100"}
    for stats in data["tick_ms"].values():
        assert 0 < stats["p50"] <= stats["p99"]
    assert data["centroid_error"]["cells"] >= 200
    assert 0 <= data["centroid_error"]["median"] <= data["centroid_error"]["max"] < 1e-3
    assert data["sim_realtime_factor"] > 0
    assert data["sim_H_best_ratio"] >= data["sim_H_ratio"] * (1 - 1e-12)  # H_best <= H_Lloyd
    assert "Robot.tick p50, 20 robots" in capsys.readouterr().out


def test_missing_section_is_reported_not_raised(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(bench.SECTIONS, "fleet", "adacov.tools.no_such_module:run")
    out = tmp_path / "b.json"
    assert main(["bench", "fleet", "--json", str(out)]) == 0
    assert "unavailable" in capsys.readouterr().out
    assert json.loads(out.read_text())["sections"]["fleet"].startswith("unavailable")


def test_fleet_loop_stats_pool_every_tick_once() -> None:
    from types import SimpleNamespace

    from adacov.tools.bench.fleet import pooled_loop_stats

    def state(robot: str, seq: int, period_ms: float, late_ms: float = 0.0) -> SimpleNamespace:
        return SimpleNamespace(
            robot=robot, seq=seq, loop={"period_ms": period_ms, "late_ms": late_ms}
        )

    # two robots x 100 ticks 1 ms off the 100 ms period; robot b had one 30 ms late wake (a
    # 130 ms period then a 70 ms one) and its late state was heard twice: counted once
    states = [state(r, k, 101.0 if k % 2 else 99.0) for r in "ab" for k in range(100)]
    states[150] = state("b", 50, 130.0, 30.0)
    states[151] = state("b", 51, 70.0)
    states.append(state("b", 50, 130.0, 30.0))
    stats = pooled_loop_stats(states, 0.1)
    assert stats["ticks_pooled"] == 200
    assert stats["period_err_max_ms"] == pytest.approx(30.0)
    # 2 of 200 ticks are 30 ms off: the 99th percentile (nearest rank 198) is still 1 ms
    assert stats["period_err_p99_ms"] == pytest.approx(1.0)
    assert stats["late_p99_ms"] == 0.0
    # no sender reported its publication lag: not a number, not a zero
    assert math.isnan(stats["publish_p99_ms"])
    lagging = [
        SimpleNamespace(
            robot="a", seq=k, loop={"period_ms": 100.0, "late_ms": 0.0, "publish_ms": k}
        )
        for k in range(1, 101)
    ]  # 1..100 ms: nearest-rank p50 is the 50th value, p99 the 99th
    stats = pooled_loop_stats(lagging, 0.1)
    assert (stats["publish_p50_ms"], stats["publish_p99_ms"]) == (50, 99)


def test_fleet_floor_talkers_publish_a_state_a_daemon_accepts(tmp_path: Path) -> None:
    """The floor's payload is a state a peer daemon accepts, with the daemons' m estimates."""
    from adacov.runtime.daemon_config import load_daemon_config
    from adacov.runtime.messages import encode_state, state_key
    from adacov.runtime.peers import peer_validator
    from adacov.tools.bench.fleet_floor import _template
    from adacov.tools.demo.fleet import LAB_M, seeded_fleet

    config, ids = seeded_fleet(tmp_path, 7447, 3, fleet="floor3", switch_at_s=None)
    me, other = (load_daemon_config(config, r) for r in ids[:2])
    msg = _template(me)
    check = peer_validator("floor3", other.params, other.params.fingerprint(), 65536, 100)
    accepted = check.validate(state_key("floor3", ids[0]), encode_state("floor3", msg))
    assert accepted is not None and check.rejected == {}
    assert len(accepted.a_hat) == LAB_M


def test_thread_cpu_is_summed_by_kind_and_adds_up_to_the_process() -> None:
    """Per-kind thread CPU of this very process: a Python thread's 0.3 s of spinning shows up
    under "python", and the kinds never add up to more than the process's utime + stime
    (/proc/PID/stat, the oracle)."""
    import os
    import threading
    import time as clock

    from adacov.tools.bench.fleet import cpu_s, thread_cpu_s

    spun, release = threading.Event(), threading.Event()

    def spin() -> None:
        end, spins = clock.thread_time() + 0.3, 0
        while clock.thread_time() < end:  # burn this thread's CPU time, nothing else
            spins += 1
        spun.set()
        release.wait()  # stay in the task list until measured

    pid = os.getpid()
    before = thread_cpu_s(pid).get("python", 0.0)
    worker = threading.Thread(target=spin)
    worker.start()
    assert spun.wait(30.0)
    kinds, total = thread_cpu_s(pid), cpu_s(pid)
    release.set()
    worker.join()
    assert kinds["python"] - before >= 0.25  # whole clock ticks of the 0.3 s
    assert sum(kinds.values()) <= total + 0.05
