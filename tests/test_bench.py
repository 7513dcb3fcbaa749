"""``adacov bench``: the JSON keys of a quick run, the reference rule, missing sections."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon

from tools import bench
from tools.cli import main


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
    assert "Robot.tick p50, 20 robots" in capsys.readouterr().out


def test_missing_section_is_reported_not_raised(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(bench.SECTIONS, "fleet", "tools.no_such_module:run")
    out = tmp_path / "b.json"
    assert main(["bench", "fleet", "--json", str(out)]) == 0
    assert "unavailable" in capsys.readouterr().out
    assert json.loads(out.read_text())["sections"]["fleet"].startswith("unavailable")
