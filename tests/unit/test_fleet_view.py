"""The monitor's pure snapshot model and the fleet command waiter, on synthetic states."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest

from adacov.runtime.commands import CommandValidator
from adacov.runtime.coverage_config import parse_coverage
from adacov.runtime.local_bus import LocalBus, LocalHub
from adacov.runtime.messages import StateMsg, alive_key, cmd_expr, encode_state, state_key
from adacov.tools.ops.fleet import CommandWaiter, send
from adacov.tools.ops.observer import attach
from adacov.tools.ops.table import lines, render
from adacov.tools.ops.view import FleetView

FLEET = "lab"
COVERAGE = {
    "region": [[0, 0], [1, 0], [1, 1], [0, 1]],
    "basis": {"grid": [2, 2], "sigma2": 0.1},
    "steering": {"gamma": 3.0, "k": 1.0, "h": 1.0, "rho_min": None},
    "estimator": {"Gamma": 1.0, "xi": 1000.0, "zeta": 1.0, "delta": 1.0, "beta": 0.1},
    "dt": 0.1,
}


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def state(robot: str, seq: int, **kw: object) -> StateMsg:
    base: dict[str, object] = dict(
        robot=robot,
        seq=seq,
        stamp_s=5.0,  # the sender's clock: deliberately unrelated to the receiver's
        pose=(0.25, 0.5, 0.1),
        velocity=(0.0, 0.0),
        a_hat=(1.0, 1.0, 1.0, 1.0),
        centroid=(0.3, 0.5),
        rho=0.1,
        alpha=0.2,
        theta=0.0,
        mode="running",
        neighbours=("r2",),
        loop={"period_p50_ms": 100.0, "period_p99_ms": 104.0, "overruns": 1, "missed": 2},
        battery_v=13.0,
        rejected={"bounds": 3},
        peers=1,
    )
    base.update(kw)
    return StateMsg(**base)  # type: ignore[arg-type]


def feed(view: FleetView, clock: FakeClock, msg: StateMsg) -> None:
    view.on_state(state_key(FLEET, msg.robot), encode_state(FLEET, msg), recv_time=clock.t)


def row(view: FleetView, robot: str):  # type: ignore[no-untyped-def]
    return next(r for r in view.snapshot().robots if r.robot == robot)


def test_row_fields_rate_and_age_use_the_local_receive_clock() -> None:
    clock = FakeClock()
    view = FleetView(FLEET, clock=clock, stale_after_s=1.0)
    view.on_liveliness(alive_key(FLEET, "r1"), True)
    for seq in range(11):  # 10 Hz for one second
        clock.t = 100.0 + 0.1 * seq
        feed(view, clock, state("r1", seq))
    clock.t += 0.3
    r = row(view, "r1")
    assert (r.status, r.mode, r.seq) == ("ok", "running", 10)
    assert r.pose == (0.25, 0.5, 0.1) and r.neighbours == ("r2",)
    assert r.rate_hz == pytest.approx(10.0)
    assert r.age_s == pytest.approx(0.3)
    assert (r.period_p99_ms, r.overruns, r.missed, r.battery_v) == (104.0, 1, 2, 13.0)
    assert r.rejected == {"bounds": 3}
    clock.t += 1.0
    assert row(view, "r1").status == "stale"


def test_lost_robots_stay_marked_and_rejoin_with_a_fresh_seq() -> None:
    clock = FakeClock()
    view = FleetView(FLEET, clock=clock)
    for r in ("r1", "r2"):
        view.on_liveliness(alive_key(FLEET, r), True)
        feed(view, clock, state(r, 50))
    view.on_liveliness(alive_key(FLEET, "r2"), False)
    snap = view.snapshot()
    assert [(r.robot, r.status) for r in snap.robots] == [("r1", "ok"), ("r2", "lost")]
    assert snap.alive == 1 and view.alive_robots() == ["r1"]
    view.on_liveliness(alive_key(FLEET, "r2"), True)  # restarted daemon: seq starts at 0 again
    feed(view, clock, state("r2", 0, mode="paused"))
    assert (row(view, "r2").status, row(view, "r2").mode) == ("ok", "paused")
    view.on_liveliness(alive_key(FLEET, "r3"), True)
    assert row(view, "r3").status == "joining"
    view.expect(["r1", "r4"])  # the roster of a fleet file
    assert row(view, "r4").status == "missing" and row(view, "r1").status == "ok"


def test_bad_payloads_are_counted_not_raised() -> None:
    clock = FakeClock()
    view = FleetView(FLEET, clock=clock)
    key = state_key(FLEET, "r1")
    view.on_state(key, encode_state(FLEET, state("r1", 9, a_hat=(1.0,), pose=(math.nan, 0, 0))))
    feed(view, clock, state("r1", 5))  # a bad first payload does not fix m = 1
    view.on_state(key, b"{not json")
    view.on_state(key, encode_state(FLEET, state("r1", 4)))  # seq going back
    view.on_state(key, encode_state(FLEET, state("r1", 6, a_hat=(1.0,))))  # wrong length
    view.on_state(state_key(FLEET, "r9"), encode_state(FLEET, state("r1", 7)))  # spoofed key
    view.on_state(key, encode_state("other", state("r1", 8)))
    snap = view.snapshot()
    assert snap.rejected == {"nonfinite": 1, "json": 1, "seq": 1, "length": 1, "key": 1, "fleet": 1}
    assert [r.seq for r in snap.robots] == [5]


def test_fleet_line_rho_bar_and_consensus_error_match_eqs_26_27() -> None:
    clock = FakeClock()
    view = FleetView(FLEET, clock=clock)
    a = {"r1": (1.0, 2.0, 3.0, 4.0), "r2": (2.0, 2.0, 2.0, 2.0), "r3": (0.5, 1.0, 0.0, 9.0)}
    rho = {"r1": 0.1, "r2": 0.4, "r3": 0.7}
    for r in a:
        view.on_liveliness(alive_key(FLEET, r), True)
        feed(view, clock, state(r, 1, a_hat=a[r], rho=rho[r]))
    view.on_liveliness(alive_key(FLEET, "r3"), False)  # a lost robot leaves the fleet metrics
    snap = view.snapshot()
    A = np.array([a["r1"], a["r2"]])
    c_a = sum(float(np.sum((len(A) * A[i] - A.sum(axis=0)) ** 2)) for i in range(len(A)))
    assert snap.rho_bar == pytest.approx(0.25)
    assert snap.c_a == pytest.approx(c_a)
    assert snap.H is None  # no coverage config: no region to integrate over
    json.loads(snap.to_json())


def test_coverage_cost_with_the_config_matches_a_dense_grid() -> None:
    params = parse_coverage(COVERAGE)
    clock = FakeClock()
    view = FleetView(FLEET, clock=clock, params=params, fingerprint=params.fingerprint())
    a1, a2 = (1.0, 2.0, 3.0, 4.0), (3.0, 2.0, 1.0, 0.0)
    fp = params.fingerprint()
    feed(view, clock, state("r1", 1, pose=(0.3, 0.3, 0.0), a_hat=a1, fingerprint=fp))
    feed(view, clock, state("r2", 1, pose=(0.7, 0.6, 0.0), a_hat=a2, fingerprint=fp))
    feed(view, clock, state("r3", 1, pose=(5.0, 0.5, 0.0), fingerprint=fp))  # outside Q
    feed(view, clock, state("r4", 1, fingerprint="ffffffffffffffff"))  # another config
    snap = view.snapshot()
    n = 400  # midpoint rule on the unit square, cells by nearest robot
    g = (np.arange(n) + 0.5) / n
    X, Y = np.meshgrid(g, g)
    Q = np.stack([X.ravel(), Y.ravel()], axis=1)
    a = (np.array(a1) + np.array(a2)) / 2
    phi = params.basis.K_many(Q) @ a
    P = np.array([[0.3, 0.3], [0.7, 0.6]])
    d2 = ((Q[:, None, :] - P[None, :, :]) ** 2).sum(axis=2).min(axis=1)
    assert pytest.approx(float(np.sum(d2 * phi) / n**2), rel=1e-3) == snap.H
    assert snap.rejected == {"bounds": 1, "fingerprint": 1}
    assert snap.foreign == {"r4": "ffffffffffffffff"}


def test_render_marks_lost_robots_in_red() -> None:
    from rich.console import Console

    clock = FakeClock()
    view = FleetView(FLEET, clock=clock)
    feed(view, clock, state("r1", 1))
    view.on_liveliness(alive_key(FLEET, "r1"), False)
    console = Console(record=True, width=200, color_system="truecolor", file=io.StringIO())
    console.print(render(view.snapshot()))
    assert "\x1b[1;31mlost" in console.export_text(styles=True, clear=False)
    assert "H = n/a" in console.export_text()


def test_plain_lines_carry_the_table_content() -> None:
    clock = FakeClock()
    view = FleetView(FLEET, clock=clock)
    view.expect(["r0"])
    feed(view, clock, state("r1", 1, pose=(0.25, 0.75, 0.1), rho=0.125))
    text = lines(view.snapshot(), "demo heading").splitlines()
    assert text[0] == "demo heading"
    assert text[1] == "  r0: missing, no state yet"
    assert "r1: ok" in text[2] and "(0.25, 0.75)" in text[2] and "ρ 0.125" in text[2]
    assert text[3].startswith("  ρ̄ = 0.1250 m")


def test_stalls_and_safety_interventions_are_shown() -> None:
    from rich.console import Console

    clock = FakeClock()
    view = FleetView(FLEET, clock=clock)
    feed(view, clock, state("r1", 1, stall=True, intervention="stall", safety={"stall": 2}))
    feed(view, clock, state("r2", 1, intervention="sonar", safety={"sonar": 1, "stall": 1}))
    r1 = row(view, "r1")
    assert (r1.stall, r1.intervention, r1.safety) == (True, "stall", {"stall": 2})
    text = lines(view.snapshot()).splitlines()
    assert "safety STALL stall:2 holds" in text[1]
    assert "safety sonar sonar:1 stall:1 holds" in text[2]
    console = Console(record=True, width=250, color_system="truecolor", file=io.StringIO())
    console.print(render(view.snapshot()))
    assert "\x1b[1;31mSTALL" in console.export_text(styles=True, clear=False)


def test_holds_link_quorum_and_shortfall_are_shown() -> None:
    from rich.console import Console

    clock = FakeClock()
    view = FleetView(FLEET, clock=clock)
    feed(view, clock, state("r1", 1, hold="link", link="down", holds={"link": 2, "odometry": 1}))
    feed(view, clock, state("r2", 1, hold="quorum", holds={"quorum": 1}, quorum=2, peers=1))
    feed(view, clock, state("r3", 1, holds={"overrun": 1}, shortfall=(0.4, 0.75)))
    r1 = row(view, "r1")
    assert (r1.hold, r1.link, r1.holds) == ("link", "down", {"link": 2, "odometry": 1})
    text = lines(view.snapshot()).splitlines()
    assert text[1].endswith("holds LINK DOWN link:2 odometry:1")
    assert text[2].endswith("holds quorum 1/2 quorum:1")
    assert text[3].endswith("holds - overrun:1 short v0.40 w0.75")
    console = Console(record=True, width=300, color_system="truecolor", file=io.StringIO())
    console.print(render(view.snapshot()))
    assert "\x1b[1;31mLINK DOWN" in console.export_text(styles=True, clear=False)


def test_kept_history_and_freshness_follow_the_injected_clocks() -> None:
    clock, wall = FakeClock(), FakeClock()
    wall.t = 1.7e9
    view = FleetView(FLEET, clock=clock, m=4, keep=True, wall_clock=wall)
    feed(view, clock, state("r1", 1))
    clock.t += 0.6
    feed(view, clock, state("r2", 1))
    view.on_state(state_key(FLEET, "r3"), b"{not json", recv_time=clock.t)
    assert [(t, w, m.robot) for t, w, m in view.history] == [
        (100.0, 1.7e9, "r1"),
        (100.6, 1.7e9, "r2"),
    ]
    assert [m.robot for _, _, m in view.since(100.3)] == ["r2"]
    clock.t += 0.5  # r1 is 1.1 s old, r2 0.5 s
    assert sorted(view.fresh(1.0)) == ["r2"] and sorted(view.fresh(2.0)) == ["r1", "r2"]
    assert view.snapshot().rejected == {"json": 1}
    view.on_liveliness(alive_key(FLEET, "r1"), False)
    assert view.tokens() == {"r1": False} and view.alive_changes == [(clock.t, "r1", False)]


def test_waiter_needs_the_new_mode_in_a_state_received_after_the_command() -> None:
    clock = FakeClock()
    view = FleetView(FLEET, clock=clock)
    for r in ("r1", "r2", "r3"):
        view.on_liveliness(alive_key(FLEET, r), True)
        feed(view, clock, state(r, 1, mode="estop" if r == "r1" else "running"))
    clock.t += 0.1
    waiter = CommandWaiter("estop", ["r1", "r2", "r3"], clock.t, view.latest)
    assert waiter.pending() == ["r1", "r2", "r3"]  # r1's estop predates the command
    clock.t += 0.05
    feed(view, clock, state("r1", 2, mode="estop"))
    feed(view, clock, state("r2", 2, mode="estop"))
    feed(view, clock, state("r3", 2, mode="running"))
    assert waiter.pending() == ["r3"] and not waiter.hopeless()
    assert waiter.outcome("r2").after_s == pytest.approx(0.05)
    assert waiter.outcome("r3").reason == "mode running"
    view.on_liveliness(alive_key(FLEET, "r3"), False)
    assert waiter.outcome("r3").reason == "lost" and waiter.hopeless()
    assert CommandWaiter("start", ["r9"], clock.t, view.latest).outcome("r9").reason == "no state"


def test_clear_is_done_once_no_robot_is_latched_and_start_names_the_latch() -> None:
    clock = FakeClock()
    view = FleetView(FLEET, clock=clock)
    sent = clock.t
    clock.t += 0.1
    feed(view, clock, state("r1", 1, mode="running"))  # clear leaves a running robot running
    feed(view, clock, state("r2", 1, mode="estop"))
    clear = CommandWaiter("clear", ["r1", "r2"], sent, view.latest)
    assert clear.pending() == ["r2"] and clear.outcome("r2").reason == "mode estop"
    start = CommandWaiter("start", ["r2"], sent, view.latest)
    assert "send clear first" in start.outcome("r2").reason
    feed(view, clock, state("r2", 2, mode="paused"))
    assert clear.pending() == [] and clear.outcome("r2").mode == "paused"


def test_commands_go_out_on_the_cmd_keys_and_validate() -> None:
    hub = LocalHub()
    got: list[tuple[str, bytes]] = []
    with LocalBus(hub) as tool, LocalBus(hub) as robot:
        robot.subscribe(cmd_expr(FLEET), lambda k, p: got.append((k, p)))
        send(tool, FLEET, "estop", None, 0)
        send(tool, FLEET, "start", "r2", 1)
    v = CommandValidator(FLEET)
    cmds = [v.validate(k, p) for k, p in got]
    assert [(c.command, c.target) for c in cmds if c] == [("estop", None), ("start", "r2")]
    assert [k for k, _ in got] == ["adacov/lab/cmd", "adacov/lab/cmd/r2"]


def test_attach_feeds_a_view_from_a_bus() -> None:
    clock = FakeClock()
    hub = LocalHub(clock=clock)
    view = FleetView(FLEET, clock=clock)
    with LocalBus(hub) as monitor, LocalBus(hub) as robot:
        robot.declare_token(alive_key(FLEET, "r1"))
        attach(view, monitor, FLEET)
        robot.put(state_key(FLEET, "r1"), encode_state(FLEET, state("r1", 1)))
        assert view.alive_robots() == ["r1"] and row(view, "r1").status == "ok"
    assert row(view, "r1").status == "lost"
    assert view.snapshot().rho_bar is None  # nobody left to average over


def test_ops_config_from_fleet_and_robot_files(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import argparse

    from adacov.runtime.config import ConfigError
    from adacov.tools.ops.bus import load_ops_config

    fleet_file = tmp_path / "fleet.yaml"
    fleet_file.write_text(
        json.dumps(
            {
                "fleet": "lab",
                "coverage": COVERAGE,
                "bus": {"connect": ["tcp/10.0.0.1:7447"]},
                "robots": {"a": {"bus": {"listen": ["tcp/0.0.0.0:7451"]}}, "b": {}},
            }
        )
    )
    robot_file = tmp_path / "robot.yaml"
    robot_file.write_text(json.dumps({"fleet": "lab", "robot": {"id": "a"}}))

    def ns(**kw: object) -> argparse.Namespace:
        base = dict(config=None, fleet=None, connect=[], listen=[], zenoh_config=None)
        return argparse.Namespace(**{**base, **kw})

    cfg = load_ops_config(ns(config=str(fleet_file)))
    assert cfg.fleet == "lab" and cfg.roster == ("a", "b")
    assert cfg.connect == ("tcp/10.0.0.1:7447", "tcp/127.0.0.1:7451")
    assert cfg.coverage_params().basis.m == 4
    cfg = load_ops_config(ns(config=str(robot_file), fleet="other", connect=["tcp/127.0.0.1:9"]))
    assert (cfg.fleet, cfg.roster, cfg.connect) == ("other", (), ("tcp/127.0.0.1:9",))
    assert load_ops_config(ns()).connect == ("tcp/127.0.0.1:7447",) and cfg.coverage is None
    with pytest.raises(ConfigError, match="zenoh-config"):
        load_ops_config(ns(zenoh_config=str(tmp_path / "nope.json5")))


def test_a_bad_config_exits_2_before_any_session(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from adacov.tools.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text(json.dumps({"coverage": {**COVERAGE, "region": [[0, 0], [1, 1], [1, 0]]}}))
    for argv in (["monitor", "--once"], ["fleet", "estop"], ["record", "--out", "x.mcap"]):
        with pytest.raises(SystemExit) as exc:
            main([*argv, "--config", str(bad), "--connect", "tcp/127.0.0.1:9"])
        assert exc.value.code == 2
        assert "coverage.region" in capsys.readouterr().err


def test_suspects_are_shown_with_who_suspects_them_among_robots_not_lost() -> None:
    from rich.console import Console

    clock = FakeClock()
    view = FleetView(FLEET, clock=clock)
    feed(view, clock, state("r1", 1, suspects=("r4",)))
    feed(view, clock, state("r2", 1, suspects=("r4", "r3")))
    feed(view, clock, state("r3", 1, suspects=("r2",)))
    view.on_liveliness(alive_key(FLEET, "r3"), False)  # a lost robot's view no longer counts
    snap = view.snapshot()
    assert snap.suspected == {"r3": ["r2"], "r4": ["r1", "r2"]}
    assert json.loads(snap.to_json())["suspected"] == {"r3": ["r2"], "r4": ["r1", "r2"]}
    text = lines(snap).splitlines()
    assert text[1].endswith("suspects r4") and text[2].endswith("suspects r4,r3")
    assert text[-1].endswith("suspected: r3 by r2; r4 by r1,r2")
    console = Console(record=True, width=300, color_system="truecolor", file=io.StringIO())
    console.print(render(snap))
    assert "\x1b[33mr4,r3" in console.export_text(styles=True, clear=False)
