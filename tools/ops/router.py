"""``adacov router``: a zenoh session in ``router`` mode, in Python (no zenohd binary needed).

A base station or the demo laptop runs one so clients (monitor, recorder) and peers (daemons) find
each other; the daemons keep working peer-to-peer without it. Runs until SIGINT or SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path
from typing import Any

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--listen",
        action="append",
        metavar="EP",
        help=f"endpoint to listen on, repeatable (default {DEFAULT_LISTEN}; "
        "tcp/0.0.0.0:7447 for a base station)",
    )
    parser.add_argument("--connect", action="append", metavar="EP", help="another router")
    parser.add_argument(
        "--zenoh-config", type=Path, metavar="FILE", help="a zenoh json5 file (e.g. router.json5)"
    )


def router_config(args: argparse.Namespace) -> Any:
    import zenoh

    if args.zenoh_config is not None:
        cfg = zenoh.Config.from_file(str(args.zenoh_config))
    else:
        cfg = zenoh.Config()
    cfg.insert_json5("mode", '"router"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    if args.listen or args.zenoh_config is None:
        cfg.insert_json5("listen/endpoints", json.dumps(args.listen or [DEFAULT_LISTEN]))
    if args.connect:
        cfg.insert_json5("connect/endpoints", json.dumps(args.connect))
    return cfg


def run(args: argparse.Namespace) -> int:
    import zenoh

    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        cfg = router_config(args)
    except (zenoh.ZError, OSError, ValueError) as exc:
        print(f"config error: {exc}", file=sys.stderr)
        return 2
    try:
        session_cm = zenoh.open(cfg)
    except zenoh.ZError as exc:  # most often: the port is taken
        print(f"router: cannot open zenoh: {exc}", file=sys.stderr)
        return 3
    with session_cm as session:
        endpoints = json.loads(cfg.get_json("listen/endpoints"))
        # the demo and the tests wait for this line before starting daemons
        print(f"router {session.info.zid()} listening on {' '.join(endpoints)}", flush=True)
        stop.wait()  # the signal handler sets it (lock waits are interruptible on POSIX)
    print("router: stopped", flush=True)
    return 0
