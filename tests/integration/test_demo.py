"""``adacov demo`` end to end: four daemons and a router converge to a centroidal Voronoi
configuration of the light (checked against Lloyd's algorithm), and Ctrl-C stops all of them."""

from __future__ import annotations

import json
import signal
import subprocess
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
            proc.send_signal(signal.SIGINT)
            assert proc.wait(30.0) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
    text = stdout.read_text()
    assert "daemons stopped cleanly" in text, text[-3000:]
    for r in ("loop-1", "loop-2", "loop-3", "loop-4"):
        log = (out / "logs" / f"{r}.log").read_text()
        assert "base stopped" in log and "stopped (exit 0)" in log
    assert "router: stopped" in (out / "logs" / "router.log").read_text()
    assert json.loads((out / "summary.json").read_text())["robots"] == 4


def test_the_demo_is_watched_and_stopped_with_the_tools_defaults(tmp_path: Path) -> None:
    """A plain-TCP demo's router takes the tools' default endpoint when it is free, and
    ``adacov monitor`` / ``adacov fleet estop`` with no flags find its fleet; otherwise the demo
    prints the flags, which are then used exactly as printed."""
    from adacov.tools.demo.command import DEFAULT_ROUTER_PORT
    from adacov.tools.demo.fleet import port_is_free

    default_free = port_is_free(DEFAULT_ROUTER_PORT)
    out, stdout = tmp_path / "demo", tmp_path / "demo.out"
    cmd = adacov_cmd("demo", "--insecure", "--no-tui", "--no-plots", "--out", str(out))
    with stdout.open("wb") as f:
        proc = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT)
        try:
            assert poll(lambda: "online 4/4" in stdout.read_text(), 60.0), stdout.read_text()
            lines = stdout.read_text().splitlines()
            watch = next(x for x in lines if x.startswith("watch it:")).split(":", 1)[1].split()
            estop = next(x for x in lines if x.startswith("stop it:")).split(":", 1)[1].split()
            if default_free:
                assert watch == ["adacov", "monitor"] and estop == ["adacov", "fleet", "estop"]
            mon = subprocess.run(
                adacov_cmd(*watch[1:], "--once", "--json"),
                capture_output=True,
                text=True,
                timeout=60,
            )
            assert mon.returncode == 0, mon.stderr
            snap = json.loads(mon.stdout)
            assert snap["fleet"] == "demo"
            assert {r["robot"]: r["status"] for r in snap["robots"]} == {
                f"loop-{i}": "ok" for i in range(1, 5)
            }
            stop = subprocess.run(
                adacov_cmd(*estop[1:]), capture_output=True, text=True, timeout=60
            )
            assert stop.returncode == 0, stop.stdout + stop.stderr
            assert stop.stdout.count("estop") == 4
            proc.send_signal(signal.SIGINT)
            assert proc.wait(30.0) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
