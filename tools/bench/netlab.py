"""``adacov bench netlab``: the 4-robot loopback fleet split over two network namespaces.

Each scenario is a script of network events (tools/bench/netlab_fleet.py) and a reduction of
what the recorder heard to a row of issue 12's table (tools/netlab/measure.py). Variants are
fleet settings side by side: the transport, the lease, ``daemon.stale_after_s`` and the seed
endpoints. Needs root; numbers on a shared 2-core machine are pessimistic.
``python -m adacov.tools.bench.netlab --variant new --impair 0.3:50 --duration 60``.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from adacov.tools.bench.netlab_fleet import ROBOT_SIDE, VARIANTS, Run, Variant, run_script

ALL = list(ROBOT_SIDE)


def converge(
    v: Variant, loss: float, delay_ms: float, duration_s: float, keep: Path | None = None
) -> dict[str, Any]:
    """Impair a <-> b, start everything, run ``duration_s``; the table row over the run."""
    from adacov.tools.netlab.measure import table_row

    script = [("run", "wait", duration_s), ("end", "wait", 0.0)]
    run = run_script(v, script, keep, impair=(loss, delay_ms))
    row = table_row(run.states, ALL, run.params, run.marks["start"], run.marks["end"])
    row["relay"] = run.relay
    return {"variant": v.name, "loss": loss, "delay_ms": delay_ms, "duration_s": duration_s, **row}


def partition(
    v: Variant, before_s: float, cut_s: float, after_s: float, keep: Path | None = None
) -> dict[str, Any]:
    """Converge for ``before_s``, cut a from b for ``cut_s``, heal, watch ``after_s``: the times
    each side took to see only its own and to settle, then the whole fleet after the heal."""
    from adacov.tools.netlab.measure import table_row

    script = [("converge", "wait", before_s), ("cut", "cut", None), ("cut_wait", "wait", cut_s),
              ("heal", "heal", None), ("after", "wait", after_s), ("end", "wait", 0.0)]  # fmt: skip
    run = run_script(v, script, keep)
    m, states, params = run.marks, run.states, run.params
    out: dict[str, Any] = {"variant": v.name, "before_s": before_s, "cut_s": cut_s}
    out["before"] = table_row(states, ALL, params, m["start"], m["cut"])
    for side in ("a", "b"):
        robots = [r for r, x in ROBOT_SIDE.items() if x == side]
        out[f"cut_{side}"] = table_row(states, robots, params, m["cut"], m["heal"])
    out["after"] = table_row(states, ALL, params, m["heal"], m["end"])
    return out


def router_killed(
    v: Variant, before_s: float, down_s: float, after_s: float, keep: Path | None = None
) -> dict[str, Any]:
    """Converge, SIGKILL the router and loop-4, restart loop-4 ``down_s`` later (the router
    stays dead): does it find its peers, and does it drive before it does?"""
    script = [("converge", "wait", before_s), ("kill", "kill", ("router", "loop-4")),
              ("down", "wait", down_s), ("restart", "restart", "loop-4"),
              ("after", "wait", after_s)]  # fmt: skip
    run = run_script(v, script, keep)
    t_restart = run.marks["restart"]
    mine = [m for t, m in run.states if m.robot == "loop-4" and t >= t_restart]
    # what the restarted daemon itself reports to systemd (STATUS=...), not what a recorder,
    # itself reconnecting, happens to hear
    return {
        "variant": v.name,
        "down_s": down_s,
        "restart_ready_after_s": _first(run, t_restart, "READY=1"),
        "restart_sees_3_after_s": _first(run, t_restart, ", 3 peers"),
        "restart_status": [text for _, text in run.status][-1:],
        "restart_max_speed_m_s": max((abs(m.velocity[0]) for m in mine), default=0.0),
        "others_keep_3": all(
            m.peers >= 2 for t, m in run.states if m.robot != "loop-4" and t >= t_restart + 5
        ),
    }


def isolated_restart(
    v: Variant, before_s: float, alone_s: float, after_s: float, keep: Path | None = None
) -> dict[str, Any]:
    """Converge, kill loop-3 and loop-4, cut b off, restart loop-4 alone there for ``alone_s``
    (it never sees a peer: the quorum must hold it), heal, watch ``after_s``."""
    script = [("converge", "wait", before_s), ("kill", "kill", ("loop-3", "loop-4")),
              ("cut", "cut", None), ("restart", "restart", "loop-4"), ("alone", "wait", alone_s),
              ("heal", "heal", None), ("after", "wait", after_s)]  # fmt: skip
    run = run_script(v, script, keep)
    t_restart, t_heal = run.marks["restart"], run.marks["heal"]
    mine = [(t, m) for t, m in run.states if m.robot == "loop-4" and t >= t_restart]
    alone = [m for t, m in mine if t < t_heal]
    start_pose = alone[0].pose if alone else None
    moved = max((_dist(m.pose, start_pose) for m in alone), default=0.0) if start_pose else 0.0
    return {
        "variant": v.name,
        "alone_states": len(alone),
        "alone_max_speed_m_s": max((abs(m.velocity[0]) for m in alone), default=0.0),
        "alone_moved_m": moved,
        "alone_status": sorted({text for t, text in run.status if t < t_heal}),
        # loop-3 stays dead: the two of side a are all there is to see
        "after_heal_sees_2_s": _first(run, t_heal, ", 2 peers"),
        "after_heal_first_motion_s": next(
            (t - t_heal for t, m in mine if t >= t_heal and abs(m.velocity[0]) > 0.01), None
        ),
    }


def _first(run: Run, since: float, text: str) -> float | None:
    """Seconds from ``since`` to the restarted daemon's first sd_notify line containing ``text``."""
    return next((t - since for t, line in run.status if t >= since and text in line), None)


def _dist(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    return float(((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2) ** 0.5)


def format_row(r: dict[str, Any]) -> str:
    def s(x: float | None, f: str = ".1f") -> str:
        return "never" if x is None else format(x, f)

    changes = r["peer_changes"].values()
    return (
        f"{r['variant']:15s} {r['loss']:4.0%} {r['delay_ms']:4.0f} ms | all see 3: "
        f"{s(r['all_peers_s'])} s | rho<0.01 from {s(r['rho_settled_s'])} s | end "
        f"{s(r['end_rho_bar_m'], '.4f')} / {s(r['end_H'], '.1f')} | changes "
        f"{min(changes)}-{max(changes)} ({r['changes_per_min']:.1f}/min max) | short "
        f"{max(r['short_fraction'].values()):.0%} | held "
        f"{max(r.get('held_fraction', {'-': 0.0}).values()):.0%}"
    )


#: ``adacov bench netlab``: the configuration before and after issue 12 under its impairments
BENCH_IMPAIRMENTS = ((0.0, 0.0), (0.3, 0.0), (0.3, 50.0))


def run(quick: bool) -> dict[str, Any]:
    """Rows of the issue's table for ``old`` and ``new`` (60 s runs; 20 s with ``quick``)."""
    from adacov.tools.netlab.lab import unavailable

    why = unavailable()
    if why is not None:
        raise ImportError(f"netlab: {why}")  # the bench prints the section as unavailable
    duration = 20.0 if quick else 60.0
    rows: list[tuple[str, Any, str, str]] = []
    results = []
    for name in ("old", "new"):
        for loss, delay in BENCH_IMPAIRMENTS:
            r = converge(VARIANTS[name], loss, delay, duration)
            results.append(r)
            label = f"{name}, {loss:.0%} loss, {delay:g} ms"
            rows += [
                (f"{label}: all see 3 peers after", _num(r["all_peers_s"]), "s", ""),
                (f"{label}: rho_bar < 0.01 from", _num(r["rho_settled_s"]), "s", ""),
                (f"{label}: end rho_bar", _num(r["end_rho_bar_m"]), "m", "<= 0.01"),
                (f"{label}: end H", _num(r["end_H"]), "", "within 1 % of 0 % loss"),
                (f"{label}: peer-count changes (max)", r["changes_per_min"], "/min", "<= 1"),
            ]
    return {"rows": rows, "json": {"duration_s": duration, "runs": results}}


def _num(x: float | None) -> float:
    return float("nan") if x is None else float(x)


#: the events scenarios of ``main``: option -> (metavar, the scenario)
EVENTS: dict[str, tuple[tuple[str, str, str], Callable[..., dict[str, Any]]]] = {
    "partition": (("BEFORE", "CUT", "AFTER"), partition),
    "router_killed": (("BEFORE", "DOWN", "AFTER"), router_killed),
    "isolated": (("BEFORE", "ALONE", "AFTER"), isolated_restart),
}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m adacov.tools.bench.netlab")
    p.add_argument("--variant", action="append", choices=sorted(VARIANTS))
    p.add_argument("--impair", action="append", help="LOSS:DELAY_MS, e.g. 0.3:50 (repeatable)")
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--json", help="append the rows (JSON lines) to this file")
    p.add_argument("--keep", type=Path, help="keep the fleet file, logs and recording here")
    for dest, (metavar, _) in EVENTS.items():
        flag = "--" + dest.replace("_", "-")
        p.add_argument(flag, dest=dest, nargs=3, type=float, metavar=metavar)
    args = p.parse_args(argv)
    names = args.variant or ["old"]
    event = next((d for d in EVENTS if getattr(args, d)), None)
    for name in names:
        if event is not None:
            res = EVENTS[event][1](VARIANTS[name], *getattr(args, event), args.keep)
            _print_event(name, res)
            _append(args.json, res)
            continue
        for spec in args.impair or ["0:0", "0.3:0", "0.3:50"]:
            loss, _, delay = spec.partition(":")
            row = converge(VARIANTS[name], float(loss), float(delay or 0), args.duration, args.keep)
            print(format_row(row), flush=True)
            _append(args.json, row)
    return 0


def _print_event(name: str, res: dict[str, Any]) -> None:
    """A partition as four table rows; the other events as their JSON."""
    if "cut_a" not in res:
        print(json.dumps(res), flush=True)
        return
    for part in ("before", "cut_a", "cut_b", "after"):
        row = {"variant": name, "loss": 0.0, "delay_ms": 0.0, **res[part]}
        print(f"{name} {part}: " + format_row(row), flush=True)


def _append(path: str | None, row: dict[str, Any]) -> None:
    if path:
        with open(path, "a") as f:
            f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))
    sys.exit(main())
