"""The netlab table row from recorded states: first time everyone sees everyone, settling time
of ρ̄, peer-count changes after the fleet first meshed (hand-built state sequences)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from adacov.runtime.messages import StateMsg
from adacov.tools.netlab.measure import Timeline, peer_flaps, settled_time, table_row

ROBOTS = ["r1", "r2", "r3"]


def state(robot: str, peers: int, rho: float, x: float) -> StateMsg:
    return StateMsg(
        robot=robot,
        seq=1,
        stamp_s=0.0,
        pose=(x, 1.0, 0.0),
        velocity=(0.0, 0.0),
        a_hat=(1.0,),
        centroid=(x, 1.0),
        rho=rho,
        alpha=0.0,
        theta=0.0,
        mode="running",
        peers=peers,
    )


def series(peers: dict[str, list[int]], rho: list[float]) -> list[tuple[float, StateMsg]]:
    """One state per robot per 0.1 s step, robots staggered by 0.01 s."""
    out = []
    for k, rh in enumerate(rho):
        for i, r in enumerate(ROBOTS):
            out.append((100.0 + 0.1 * k + 0.01 * i, state(r, peers[r][k], rh, float(i))))
    return out


def test_row_times_and_flaps() -> None:
    peers = {
        "r1": [0, 1, 2, 2, 2, 2, 2, 2, 2, 2],
        "r2": [0, 0, 2, 2, 1, 2, 2, 2, 2, 2],  # dropped one peer once after meshing: 2 changes
        "r3": [0, 0, 1, 2, 2, 2, 2, 2, 2, 2],
    }
    rho = [1.0, 0.5, 0.2, 0.05, 0.009, 0.02, 0.008, 0.007, 0.006, 0.005]
    states = series(peers, rho)
    row = table_row(states, ROBOTS, None, 100.0, 101.0)
    # all three report 2 peers first at step 3 (r3's state at 100.32)
    assert row["all_peers_s"] == pytest.approx(0.32)
    # ρ̄ dips below 0.01 at step 4 but comes back above at step 5; it stays below from step 6,
    # once the newest state of every robot is below (r3's at 100.62 completes that)
    assert row["rho_settled_s"] == pytest.approx(0.62)
    assert row["peer_changes"] == {"r1": 0, "r2": 2, "r3": 0}
    assert row["short_fraction"]["r2"] == pytest.approx(1 / 8)
    assert row["end_rho_bar_m"] == pytest.approx(0.005)
    assert row["end_H"] is None  # no coverage params given


def test_never_meshed_and_never_settled() -> None:
    states = series({r: [1] * 5 for r in ROBOTS}, [0.5] * 5)
    row = table_row(states, ROBOTS, None, 100.0, 101.0)
    assert row["all_peers_s"] is None and row["rho_settled_s"] is None
    assert peer_flaps(states, "r1", 2, 100.0, 101.0) == (0, 1.0, 0.0)


def test_timeline_keeps_only_the_window() -> None:
    states = series({r: [2] * 5 for r in ROBOTS}, [0.001] * 5)
    tl = Timeline.build(states, 100.15, 100.35)  # steps 2 and 3: six states
    assert tl.times_s[0] == pytest.approx(0.05) and len(tl.times_s) == 6
    assert settled_time(tl, lambda snap: len(snap) == 3) == pytest.approx(0.07)


def test_held_fraction_counts_states_that_held_a_peer() -> None:
    states = series({r: [2] * 10 for r in ROBOTS}, [0.5] * 10)
    # r1 held one peer on an old state in 3 of its 10 states (a stall the hold rode out)
    states = [
        (t, replace(m, peers_held=1) if m.robot == "r1" and 3 <= k // 3 < 6 else m)
        for k, (t, m) in enumerate(states)
    ]
    row = table_row(states, ROBOTS, None, 100.0, 101.0)
    assert row["held_fraction"] == {"r1": 0.3, "r2": 0.0, "r3": 0.0}
    assert row["peer_changes"] == {"r1": 0, "r2": 0, "r3": 0}


def test_the_lab_applies_the_sysctl_file_robots_ship() -> None:
    """netlab's "new" variant is what configs/ ship: the settings of 90-adacov-tcp.conf, read
    as sysctl.d reads it (comments skipped, "-" = ignore a failure, not part of the key)."""
    from adacov.tools.bench.netlab_fleet import VARIANTS, sysctl_file

    text = "# a comment\n; another\n\nnet.a.b = 1\n-net.c.d=1000  \n"
    assert sysctl_file(text) == {"net.a.b": "1", "net.c.d": "1000"}
    assert VARIANTS["new"].sysctl == {
        "net.ipv4.tcp_thin_linear_timeouts": "1",
        "net.ipv4.tcp_rto_max_ms": "1000",
    }
