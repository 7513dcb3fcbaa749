"""``adacov monitor``: a live terminal table of the fleet over zenoh, or one JSON snapshot.

Joins the fleet as a peer, feeds every state and liveliness event into a ``FleetView`` and redraws
it with rich. Robots whose liveliness token vanished stay in the table, marked ``lost`` in red.
The coverage cost H needs the region and basis, which the state does not carry: pass ``--config``
(a robot or fleet YAML with a ``coverage`` section); without it the H column reads "n/a".
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any

from adacov.tools.ops.bus import add_bus_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_bus_arguments(parser)
    parser.add_argument("--once", action="store_true", help="collect for --wait s, print, exit")
    parser.add_argument("--json", action="store_true", help="with --once: print JSON")
    parser.add_argument(
        "--wait", type=float, default=2.0, metavar="S", help="collect window for --once (2 s)"
    )
    parser.add_argument(
        "--stale-after", type=float, default=1.0, metavar="S", help="state age shown as stale"
    )
    parser.add_argument("--refresh-hz", type=float, default=4.0, help="table redraws per second")


def attach(view: Any, bus: Any, fleet: str) -> list[Any]:
    """Subscribe ``view`` to the fleet's states and liveliness on ``bus``; returns the handles."""
    from adacov.runtime.messages import alive_expr, state_expr

    return [
        bus.subscribe(state_expr(fleet), lambda k, p: view.on_state(k, p)),
        bus.watch_liveliness(alive_expr(fleet), view.on_liveliness),
    ]


def _num(value: float | None, fmt: str) -> str:
    return "-" if value is None or not math.isfinite(value) else format(value, fmt)


_STATUS_STYLE = {
    "ok": "green",
    "stale": "yellow",
    "lost": "bold red",
    "joining": "cyan",
    "missing": "bold red",
}
_MODE_STYLE = {"running": "green", "paused": "yellow", "estop": "bold red", "fault": "bold red"}


def render(snap: Any) -> Any:
    """A rich Table of a FleetSnapshot (robots, then the fleet line as the caption)."""
    from rich.table import Table

    table = Table(title=f"adacov fleet '{snap.fleet}' — {snap.alive} ok / {len(snap.robots)} seen")
    for col in ("robot", "status", "mode", "x m", "y m", "ψ rad", "ρ m", "α rad", "neighbours"):
        table.add_column(col)
    for col in ("rate Hz", "p99 ms", "age s", "battery V", "rejected"):
        table.add_column(col, justify="right")
    for r in snap.robots:
        pose = r.pose or (None, None, None)
        rej = sum(r.rejected.values())
        reasons = ", ".join(f"{k}:{v}" for k, v in r.rejected.items())
        table.add_row(
            r.robot,
            f"[{_STATUS_STYLE.get(r.status, 'white')}]{r.status}[/]",
            f"[{_MODE_STYLE.get(r.mode or '', 'white')}]{r.mode or '-'}[/]",
            _num(pose[0], ".2f"),
            _num(pose[1], ".2f"),
            _num(pose[2], "+.2f"),
            _num(r.rho, ".3f"),
            _num(r.alpha, "+.2f"),
            ",".join(r.neighbours) or "-",
            _num(r.rate_hz, ".1f"),
            _num(r.period_p99_ms, ".1f"),
            _num(r.age_s, ".2f"),
            _num(r.battery_v, ".1f"),
            f"{rej} ({reasons})" if rej else "0",
        )
    H = "n/a (no --config)" if snap.H is None else f"{snap.H:.4g}"
    monitor_rej = ", ".join(f"{k}:{v}" for k, v in sorted(snap.rejected.items())) or "0"
    table.caption = (
        f"ρ̄ = {_num(snap.rho_bar, '.4f')} m   c_a = {_num(snap.c_a, '.4g')}   H = {H}   "
        f"rejected by monitor: {monitor_rej}"
        + (f"   foreign config: {', '.join(snap.foreign)}" if snap.foreign else "")
    )
    return table


def run(args: argparse.Namespace) -> int:
    from adacov.runtime.config import parse_or_exit
    from adacov.tools.ops.bus import load_ops_config, open_bus
    from adacov.tools.ops.view import FleetView

    cfg = parse_or_exit(lambda: load_ops_config(args))
    params = parse_or_exit(cfg.coverage_params)
    fingerprint = params.fingerprint() if params is not None else None
    view = FleetView(
        cfg.fleet,
        clock=time.monotonic,
        stale_after_s=args.stale_after,
        params=params,
        fingerprint=fingerprint,
    )
    view.expect(cfg.roster)
    bus = open_bus(cfg)
    try:
        attach(view, bus, cfg.fleet)
        if args.once:
            time.sleep(max(0.0, args.wait))  # a collection window, not a wait for a clock
            snap = view.snapshot()
            if args.json:
                print(snap.to_json())
            else:
                from rich.console import Console

                Console(width=None if sys.stdout.isatty() else 200).print(render(snap))
            return 0
        return _live(view, args.refresh_hz)
    finally:
        bus.close()


def _live(view: Any, refresh_hz: float) -> int:
    from rich.live import Live

    period = 1.0 / max(0.5, refresh_hz)
    try:
        with Live(render(view.snapshot()), refresh_per_second=refresh_hz, screen=False) as live:
            while True:
                time.sleep(period)
                live.update(render(view.snapshot()))
    except KeyboardInterrupt:
        print("", file=sys.stderr)
    return 0
