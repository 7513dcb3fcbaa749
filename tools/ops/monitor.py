"""``adacov monitor``: a live terminal table of the fleet over zenoh, or one JSON snapshot.

Joins the fleet as a peer, feeds every state and liveliness event into a ``FleetView`` and redraws
it with rich. Robots whose liveliness token vanished stay in the table, marked ``lost`` in red.
The coverage cost H needs the region and basis, which the state does not carry: pass ``--config``
(a robot or fleet YAML with a ``coverage`` section); without it the H column reads "n/a".
``--once`` prints its snapshot either way and exits 1 when it saw no robot at all (nothing
reachable, or the wrong fleet), so a script can tell an empty bus from a fleet.
"""

from __future__ import annotations

import argparse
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


def run(args: argparse.Namespace) -> int:
    from adacov.runtime.config import parse_or_exit
    from adacov.tools.ops.bus import choose_fleet, load_ops_config, open_bus
    from adacov.tools.ops.observer import Observer
    from adacov.tools.ops.view import FleetView

    cfg = parse_or_exit(lambda: load_ops_config(args))
    params = parse_or_exit(cfg.coverage_params)
    fingerprint = params.fingerprint() if params is not None else None
    bus = open_bus(cfg)
    fleet = choose_fleet(cfg, bus)  # no --fleet: the one fleet on the bus
    view = FleetView(
        fleet,
        clock=time.monotonic,
        stale_after_s=args.stale_after,
        params=params,
        fingerprint=fingerprint,
    )
    view.expect(cfg.roster)
    with Observer(bus, fleet, view=view):
        if args.once:
            time.sleep(max(0.0, args.wait))  # a collection window, not a wait for a clock
            return _once(view.snapshot(), as_json=args.json, wait_s=args.wait)
        return _live(view, args.refresh_hz)


def _once(snap: Any, *, as_json: bool, wait_s: float) -> int:
    """Print the snapshot; 1 with one line on stderr when no robot was seen (only the
    roster's ``missing`` rows, or none)."""
    _print_once(snap, as_json=as_json)
    if any(row.status != "missing" for row in snap.robots):
        return 0
    print(
        f"adacov monitor: no robot of fleet {snap.fleet!r} seen in {wait_s:g} s "
        "(nothing reachable at the connect endpoints, or another fleet)",
        file=sys.stderr,
    )
    return 1


def _print_once(snap: Any, *, as_json: bool) -> None:
    from adacov.tools.ops.table import render

    if as_json:
        print(snap.to_json())
        return
    from rich.console import Console

    Console(width=None if sys.stdout.isatty() else 200).print(render(snap))


def _live(view: Any, refresh_hz: float) -> int:
    from rich.live import Live

    from adacov.tools.ops.table import render

    period = 1.0 / max(0.5, refresh_hz)
    try:
        with Live(render(view.snapshot()), refresh_per_second=refresh_hz, screen=False) as live:
            while True:
                time.sleep(period)
                live.update(render(view.snapshot()))
    except KeyboardInterrupt:
        print("", file=sys.stderr)
    return 0
