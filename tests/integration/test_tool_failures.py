"""Tools that end in one line, never a traceback: a full disk under sim, plot and demo, and a
zenoh session whose close times out (real processes and real sessions on 127.0.0.1)."""

from __future__ import annotations

import contextlib
import logging
import subprocess
from pathlib import Path

import pytest
import zenoh
from helpers.disk import tiny_filesystem

from adacov.runtime.zenoh_bus import ZenohBus
from adacov.runtime.zenoh_config import BusSettings
from adacov.tools.demo.fleet import adacov_cmd, endpoint, free_ports

pytestmark = pytest.mark.integration


def adacov(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(adacov_cmd(*args), capture_output=True, text=True, timeout=240)


def assert_one_failure_line(proc: subprocess.CompletedProcess[str], tool: str, what: str) -> None:
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith(f"adacov {tool}:")]
    assert len(lines) == 1 and what in lines[0], proc.stderr


def test_sim_and_plot_on_a_full_disk(tmp_path: Path) -> None:
    with tiny_filesystem(tmp_path / "tiny", "16k") as disk:
        sim = adacov("sim", "paper", "--robots", "4", "--duration", "3", "--out", str(disk / "s"))
        assert_one_failure_line(sim, "sim", "No space left on device")
        ok = adacov("sim", "paper", "--robots", "4", "--duration", "3", "--no-plots", "--out",
                    str(tmp_path / "run"))  # fmt: skip
        assert ok.returncode == 0, ok.stderr
        plot = adacov("plot", str(tmp_path / "run"), "--out", str(disk / "plots"))
        assert_one_failure_line(plot, "plot", "No space left on device")


def test_demo_on_a_full_disk(tmp_path: Path) -> None:
    with tiny_filesystem(tmp_path / "tiny", "4k") as disk:
        demo = adacov("demo", "--no-tui", "--duration", "5", "--out", str(disk / "demo"))
        assert_one_failure_line(demo, "demo", "No space left on device")


def test_a_close_that_times_out_is_one_warning(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    def close_then_time_out(self: ZenohBus, stack: contextlib.ExitStack) -> None:
        stack.close()  # the session really closes; zenoh then reports the timeout
        raise zenoh.ZError("close operation timed out")

    monkeypatch.setattr(ZenohBus, "_close_session", close_then_time_out)
    (port,) = free_ports(1)
    bus = ZenohBus(BusSettings(mode="peer", listen=(endpoint(port),)))
    bus.open()
    with caplog.at_level(logging.WARNING, logger="adacov.bus"):
        bus.close()
    assert bus.errors["close"] == 1
    assert [r.getMessage() for r in caplog.records] == [
        "zenoh session closed with an error: close operation timed out"
    ]
    bus.close()  # idempotent


def test_router_on_a_port_in_use_and_probe_on_a_refused_port() -> None:
    """Two more field failures, each one line: a router whose port is taken, a probe whose
    base refuses the connection (exit 3: hardware or network unavailable)."""
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        router = adacov("router", "--listen", f"tcp/127.0.0.1:{port}", "--insecure")
    assert router.returncode != 0 and "Traceback" not in router.stderr, router.stderr
    failures = [ln for ln in router.stderr.splitlines() if "Address already in use" in ln]
    assert len(failures) == 1 and ".rs:" not in failures[0], router.stderr  # no Rust location
    (closed,) = free_ports(1)
    probe = adacov("probe", "base", "--port", f"socket://127.0.0.1:{closed}", "--timeout", "2")
    assert probe.returncode == 3 and "Traceback" not in probe.stderr, probe.stderr
    refused = [ln for ln in probe.stderr.splitlines() if "Connection refused" in ln]
    assert len(refused) == 1, probe.stderr
