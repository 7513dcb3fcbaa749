"""``adacov bench fleet-floor`` end to end: its talker processes mesh over real zenoh sessions on
127.0.0.1, count each other as peers and are heard by the bench's observer."""

from __future__ import annotations

from pathlib import Path

from adacov.tools.bench.fleet_floor import measure


def test_floor_talkers_mesh_and_are_heard(tmp_path: Path) -> None:
    result = measure(3, 1.0, tmp_path)
    assert result["startup_ok"] == 1.0  # every talker reported the other two as live peers
    assert result["states_per_s"] > 0 and result["latency_p50_ms"] >= 0
