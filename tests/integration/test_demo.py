"""``adacov demo`` end to end: four daemons and a router converge to a centroidal Voronoi
configuration of the light (checked against Lloyd's algorithm), and Ctrl-C stops all of them."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest

from adacov.tools.demo.fleet import adacov_cmd
from adacov.tools.ops.observer import poll

pytestmark = pytest.mark.integration


def test_four_daemons_converge(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    # one light source for the whole (shortened) run: the fleet must settle on it
    cmd = adacov_cmd(
        "demo",
        "--duration",
        "30",
        "--switch-at",
        "1000",
        "--no-tui",
        "--no-plots",
        "--out",
        str(out),
    )
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=85)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["robots"] == 4 and summary["nan_count"] == 0
    assert summary["duration_s"] == pytest.approx(30.0, abs=1.0)
    # close to the centroidal Voronoi configuration Lloyd's algorithm finds from the same start
    assert summary["H_ratio"] < 1.05, summary
    assert summary["rho_bar_final"] < 0.05, summary
    assert summary["prediction_error_final"] < 0.05, summary
    assert "daemons stopped cleanly" in proc.stdout
    for r in ("loop-1", "loop-2", "loop-3", "loop-4"):
        assert "stopped (exit 0)" in (out / "logs" / f"{r}.log").read_text()
    assert (out / "trace.npz").exists() and (out / "fleet.yaml").exists()


def test_ctrl_c_stops_every_robot_and_still_writes_the_summary(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    stdout = tmp_path / "demo.out"
    cmd = adacov_cmd("demo", "--duration", "60", "--no-tui", "--no-plots", "--out", str(out))
    with stdout.open("wb") as f:
        proc = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT)
        try:
            assert poll(lambda: "online 4/4" in stdout.read_text(), 60.0), stdout.read_text()
            t0 = time.monotonic()
            proc.send_signal(signal.SIGINT)
            assert proc.wait(30.0) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
    assert time.monotonic() - t0 < 30.0
    text = stdout.read_text()
    assert "daemons stopped cleanly" in text, text[-3000:]
    for r in ("loop-1", "loop-2", "loop-3", "loop-4"):
        log = (out / "logs" / f"{r}.log").read_text()
        assert "base stopped" in log and "stopped (exit 0)" in log
    assert "router: stopped" in (out / "logs" / "router.log").read_text()
    assert json.loads((out / "summary.json").read_text())["robots"] == 4
