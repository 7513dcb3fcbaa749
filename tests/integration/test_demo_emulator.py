"""``adacov demo --base emulator``: four daemons, each on its own ``adacov arcos-emulator`` over
TCP with the field light and the safety layer, converge (Lloyd's algorithm as the oracle) and
never come closer than the safe distance (the emulators' own poses in the trace)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
import yaml

from adacov.runtime.safety import SafetyParams
from adacov.tools.demo.fleet import adacov_cmd

pytestmark = pytest.mark.integration


def test_four_daemons_over_arcos_emulators_converge_and_keep_apart(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    cmd = adacov_cmd(
        "demo", "--base", "emulator", "--duration", "40", "--switch-at", "1000",
        "--no-tui", "--no-plots", "--out", str(out),
    )  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=150)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    fleet = yaml.safe_load((out / "fleet.yaml").read_text())
    assert fleet["base"]["driver"] == "arcos" and fleet["light"]["driver"] == "field"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["robots"] == 4 and summary["base"] == "emulator" and summary["safety_layer"]
    assert summary["min_separation_m"] >= SafetyParams().separation_safe_m, summary
    assert summary["H_ratio"] < 1.1, summary
    assert summary["rho_bar_final"] < 0.1, summary
    assert "daemons stopped cleanly" in proc.stdout
    for r in ("loop-1", "loop-2", "loop-3", "loop-4"):
        log = (out / "logs" / f"{r}.log").read_text()
        assert "stopped (exit 0)" in log and "fault" not in log.split("ready")[-1].lower()
        assert "socket://127.0.0.1:" in (out / "logs" / f"emu-{r}.log").read_text()
