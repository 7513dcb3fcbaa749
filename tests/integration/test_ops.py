"""Operator tools against real daemons over zenoh on 127.0.0.1: monitor snapshot, fleet command
round trips, and the recorder killed with SIGKILL mid-run."""

from __future__ import annotations

import contextlib
import json
import math
import signal
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from helpers.disk import tiny_filesystem

from adacov.runtime.zenoh_bus import ZenohBus
from adacov.runtime.zenoh_config import BusSettings
from adacov.tools.demo.fleet import (
    Processes,
    adacov_cmd,
    daemon_cmd,
    endpoint,
    fleet_config,
    free_ports,
    write_config,
)
from adacov.tools.ops.observer import Observer, attach, poll
from adacov.tools.ops.view import FleetView
from adacov.tools.record.mcap_io import CONFIG_METADATA, read_mcap, recorded_states

pytestmark = pytest.mark.integration
FLEET = "opstest"
ROBOTS = ("loop-1", "loop-2", "loop-3")
M = 64  # the lab basis of configs/robots/loopback.yaml is 8 x 8


@dataclass
class Fleet:
    config: Path
    seed: str
    observer: Observer
    procs: Processes
    tmp: Path


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Fleet]:
    tmp = tmp_path_factory.mktemp("ops")
    seed_port, *ports = free_ports(1 + len(ROBOTS))
    seed = endpoint(seed_port)
    cfg = fleet_config(n=len(ROBOTS), ports=ports, seeds=[seed], fleet=FLEET)
    path = write_config(tmp / "fleet.yaml", cfg)
    procs = Processes(tmp / "logs")
    seed_bus = ZenohBus(BusSettings(mode="peer", listen=(seed,), lease_ms=3000))
    with Observer(seed_bus, FLEET, M) as obs:
        try:
            for robot in ROBOTS:
                procs.start(robot, daemon_cmd(path, robot))
            up = obs.wait_for(lambda s: len(s) == len(ROBOTS), 45.0)
            assert up is not None, procs.log_text("loop-1")
            yield Fleet(path, seed, obs, procs, tmp)
        finally:
            procs.stop_all(timeout_s=5.0)


def adacov(*args: str, timeout_s: float = 30.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        adacov_cmd(*args), capture_output=True, text=True, timeout=timeout_s, check=False
    )


def test_monitor_once_json_shows_every_robot(fleet: Fleet) -> None:
    out = adacov(
        "monitor",
        "--once",
        "--json",
        "--wait",
        "2.5",
        "--connect",
        fleet.seed,
        "--config",
        str(fleet.config),
    )
    assert out.returncode == 0, out.stderr
    snap = json.loads(out.stdout)
    rows = {r["robot"]: r for r in snap["robots"]}
    assert sorted(rows) == list(ROBOTS)
    for r in rows.values():
        assert r["status"] == "ok" and r["mode"] == "running"  # the loopback file autostarts
        # a rate and an age are shown (their arithmetic: test_fleet_view on an injected clock)
        assert r["rate_hz"] > 0 and r["age_s"] is not None and r["age_s"] >= 0
        assert r["period_p99_ms"] is not None and r["battery_v"] is not None
        assert set(r["neighbours"]) <= set(ROBOTS) - {r["robot"]}
    assert snap["alive"] == len(ROBOTS) and snap["rejected"] == {}
    assert snap["rho_bar"] is not None and snap["c_a"] is not None
    assert snap["H"] is not None and snap["H"] > 0  # --config gives the region and basis


@pytest.mark.parametrize("with_roster", [False, True])
def test_monitor_once_seeing_no_robot_exits_1(tmp_path: Path, with_roster: bool) -> None:
    """Nothing listens at the endpoint: the snapshot is still printed, then one line, exit 1
    (with a roster its robots are rows, all ``missing``)."""
    (port,) = free_ports(1)
    args = [
        "--config",
        str(write_config(tmp_path / "f.yaml", fleet_config(n=2, ports=[0, 0], seeds=[]))),
    ]
    args = args if with_roster else ["--fleet", FLEET]
    out = adacov("monitor", "--once", "--json", "--wait", "0.5", "--connect", endpoint(port), *args)
    assert out.returncode == 1, (out.stdout, out.stderr)
    statuses = [r["status"] for r in json.loads(out.stdout)["robots"]]
    assert statuses == (["missing", "missing"] if with_roster else [])
    lines = [ln for ln in out.stderr.splitlines() if "INSECURE" not in ln]
    assert len(lines) == 1 and lines[0].startswith("adacov monitor: no robot of fleet "), lines


def test_fleet_estop_then_clear_round_trip(fleet: Fleet) -> None:
    out = adacov("fleet", "estop", "--connect", fleet.seed, "--fleet", FLEET, "--timeout", "5")
    assert out.returncode == 0, out.stdout + out.stderr
    assert all(f"{r}" in out.stdout for r in ROBOTS)
    held = fleet.observer.wait_for(lambda s: {m.mode for m in s.values()} == {"estop"}, 2.0)
    assert held is not None and len(held) == len(ROBOTS)  # an independent subscriber agrees
    out = adacov("fleet", "start", "--connect", fleet.seed, "--fleet", FLEET, "--timeout", "1.5")
    assert out.returncode == 1 and "send clear first" in out.stdout  # estop is latched
    out = adacov("fleet", "clear", "--connect", fleet.seed, "--fleet", FLEET, "--json")
    assert out.returncode == 0, out.stdout + out.stderr
    assert {r["mode"] for r in json.loads(out.stdout)["robots"]} == {"paused"}


def test_recorder_killed_mid_run_keeps_all_but_the_last_second(fleet: Fleet) -> None:
    out = fleet.tmp / "killed.mcap"
    rec = subprocess.Popen(
        adacov_cmd(
            "record", "--out", str(out), "--connect", fleet.seed, "--config", str(fleet.config)
        ),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        assert poll(lambda: out.exists() and len(read_mcap(out).messages) >= 30 * len(ROBOTS), 30.0)
        # the kill lands mid-stream: after ten more states per robot went into the file
        grown = len(read_mcap(out).messages) + 10 * len(ROBOTS)
        assert poll(lambda: len(read_mcap(out).messages) >= grown, 30.0)
        seen = {r: m.seq for r, m in fleet.observer.fresh(math.inf).items()}
        rec.send_signal(signal.SIGKILL)
        rec.wait(5.0)
    finally:
        if rec.poll() is None:
            rec.kill()
            rec.wait()
    contents = read_mcap(out)
    assert contents.truncated  # no footer: the recorder never got to close the file
    recorded: dict[str, list[int]] = {}
    for _, msg in recorded_states(contents):
        recorded.setdefault(msg.robot, []).append(msg.seq)
    assert sorted(recorded) == list(ROBOTS)
    for robot, seqs in recorded.items():
        assert seqs == sorted(seqs)
        assert seqs[-1] >= seen[robot] - 10 - 1, (robot, seqs[-1], seen[robot])  # <= 1 s at 10 Hz
        observed = {m.seq for _, _, m in fleet.observer.since(0.0) if m.robot == robot} & set(
            range(seqs[0], seqs[-1] + 1)
        )
        assert observed <= set(seqs)  # nothing the other subscriber saw is missing in between
    assert json.loads(contents.metadata[CONFIG_METADATA]["coverage"])["basis"]["grid"] == [8, 8]
    plots = adacov("plot", str(out), "--out", str(fleet.tmp / "plots"), timeout_s=120.0)
    assert plots.returncode == 0, plots.stderr  # the cut file is a run like any other
    names = {p.stem for p in (fleet.tmp / "plots").glob("*.png")}
    # the recording carries the truth, so V of (17) is drawn too (lyapunov.png)
    assert names == {"fig3", "fig4", "cost", "map", "estimate", "lyapunov"}


def test_a_killed_robot_is_marked_lost_and_named_by_fleet_start(fleet: Fleet) -> None:
    view = FleetView(FLEET, clock=time.monotonic)
    with ZenohBus(BusSettings(mode="peer", connect=(fleet.seed,))) as bus:
        attach(view, bus, FLEET)  # the monitor's own wiring, in this process
        assert poll(lambda: {r.status for r in view.snapshot().robots} == {"ok"}, 10.0)
        assert len(view.snapshot().robots) == len(ROBOTS)
        fleet.procs.procs["loop-3"].send_signal(signal.SIGKILL)
        fleet.procs.wait("loop-3", 5.0)
        assert poll(lambda: fleet.observer.alive.get("loop-3") is False, 5.0)
        assert poll(
            lambda: {r.robot: r.status for r in view.snapshot().robots}["loop-3"] == "lost", 5.0
        )
        snap = view.snapshot()
        assert [r.robot for r in snap.robots] == list(ROBOTS) and snap.alive == 2  # kept, marked
    out = adacov(
        "fleet",
        "start",
        "--config",
        str(fleet.config),
        "--connect",
        fleet.seed,
        "--timeout",
        "2",
    )
    assert out.returncode == 1
    assert "loop-3" in out.stderr and "loop-1" not in out.stderr and "loop-2" not in out.stderr
    monitor = adacov(
        "monitor",
        "--once",
        "--json",
        "--wait",
        "1.5",
        "--config",
        str(fleet.config),
        "--connect",
        fleet.seed,
    )
    rows = {r["robot"]: r["status"] for r in json.loads(monitor.stdout)["robots"]}
    assert rows == {"loop-1": "ok", "loop-2": "ok", "loop-3": "missing"}  # from the roster
    running = fleet.observer.wait_for(
        lambda s: {r: m.mode for r, m in s.items()} == {"loop-1": "running", "loop-2": "running"},
        3.0,
    )
    assert running is not None


def test_recorder_on_a_full_disk_stops_with_one_line_and_a_valid_mcap(fleet: Fleet) -> None:
    from mcap.reader import make_reader

    with tiny_filesystem(fleet.tmp / "tiny", "64k") as disk:
        out = disk / "full.mcap"
        rec = adacov(
            "record", "--out", str(out), "--connect", fleet.seed, "--config", str(fleet.config),
            "--duration", "60", timeout_s=90.0,
        )  # fmt: skip
        assert rec.returncode == 1, rec.stderr
        lines = [ln for ln in rec.stderr.splitlines() if ln.startswith("adacov record:")]
        assert len(lines) == 1 and "Traceback" not in rec.stderr, rec.stderr
        assert "No space left on device" in lines[0] and "stopped after" in lines[0]
        kept = int(lines[0].split("stopped after ")[1].split()[0])
        with open(out, "rb") as f:
            reader = make_reader(f)  # mcap's own reader, footer and summary reading included
            reader.get_summary()
            messages = [m for _, _, m in reader.iter_messages()]
        assert len(messages) == kept > 0
        seqs = [m.sequence for m in messages if m.channel_id == messages[0].channel_id]
        assert seqs == sorted(seqs)


def test_fleet_exit_code_is_the_outcome_even_when_the_close_times_out(
    fleet: Fleet,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    caplog: pytest.LogCaptureFixture,
) -> None:
    """Issue 12: under loss, zenoh's "close operation timed out" after every robot had confirmed
    turned exit 0 into a traceback and exit 1. The outcome decides the code, the close logs."""
    import zenoh

    from adacov.tools.cli import main

    def close_then_time_out(self: ZenohBus, stack: contextlib.ExitStack) -> None:
        stack.close()
        raise zenoh.ZError("close operation timed out")

    monkeypatch.setattr(ZenohBus, "_close_session", close_then_time_out)
    base = ["--connect", fleet.seed, "--fleet", FLEET, "--timeout", "5"]
    live = ["--robot", "loop-1", "--robot", "loop-2"]  # loop-3 may be killed by another test
    assert main(["fleet", "start", *base, *live]) == 0  # they run (autostart): start is obeyed
    out = capsys.readouterr()
    assert "loop-1  ok" in out.out and "loop-2  ok" in out.out and "Traceback" not in out.err
    # the bus logs other warnings too (e.g. the INSECURE bus notice of this plain-TCP fleet):
    # what matters is that the close failure is one logged line, not a traceback
    closes = [
        m for r in caplog.records if r.name == "adacov.bus" and "closed" in (m := r.getMessage())
    ]
    assert closes == ["zenoh session closed with an error: close operation timed out"]
    assert main(["fleet", "start", *base, "--robot", "loop-1", "--robot", "ghost"]) == 1
    assert "not confirmed by ghost" in capsys.readouterr().err
