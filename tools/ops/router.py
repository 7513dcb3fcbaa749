"""``adacov router``: a zenoh session in ``router`` mode, in Python (no zenohd binary needed).

A base station or the demo laptop runs one so clients (monitor, recorder) and peers (daemons) find
each other; the daemons keep working peer-to-peer without it. Runs until SIGINT or SIGTERM.
With the fleet's ``bus.security`` (``--config``) or ``--certs`` it listens on ``tls/`` only and
enforces the same access control as every daemon (it relays, so it must filter what it takes in).
"""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path
from typing import Any

from adacov.runtime.signals import StopSignals

DEFAULT_LISTEN = "127.0.0.1:7447"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--listen",
        action="append",
        metavar="EP",
        help=f"endpoint to listen on, repeatable (default tls/ or tcp/{DEFAULT_LISTEN}; "
        "tls/0.0.0.0:7447 for a base station)",
    )
    parser.add_argument("--connect", action="append", metavar="EP", help="another router")
    parser.add_argument(
        "--zenoh-config", type=Path, metavar="FILE", help="a zenoh json5 file (e.g. router.json5)"
    )
    parser.add_argument("--config", metavar="YAML", help="the fleet's config: its bus.security")
    parser.add_argument("--fleet", help="fleet name (default: from --config)")
    parser.add_argument("--certs", metavar="DIR", help="the fleet's certificate folder")
    parser.add_argument(
        "--identity", default="router", metavar="NAME", help="DIR/NAME.pem (default router)"
    )
    parser.add_argument(
        "--insecure", action="store_true", help="plain TCP even if the config has bus.security"
    )


def router_config(args: argparse.Namespace) -> Any:
    """The router's zenoh config; raises ConfigError (bad config, plain endpoint with TLS on)."""
    from adacov.runtime.config import load_yaml
    from adacov.runtime.zenoh_config import BusSettings, make_config
    from adacov.tools.ops.bus import _security

    raw = load_yaml(args.config) if getattr(args, "config", None) else {}
    security = _security(args, raw)
    listen = args.listen
    if not listen and args.zenoh_config is None:
        listen = [f"{'tcp' if security is None else 'tls'}/{DEFAULT_LISTEN}"]
    settings = BusSettings(
        mode="router",
        listen=tuple(listen or ()),
        connect=tuple(args.connect or ()),
        zenoh_config=args.zenoh_config,
        security=security,
    )
    return settings, make_config(settings)


def run(args: argparse.Namespace) -> int:
    import zenoh

    stop = threading.Event()

    StopSignals(lambda _: stop.set()).install()  # for the process's life (runtime/signals.py)
    from adacov.runtime.zenoh_config import configured_endpoints, warn_if_insecure, zenoh_error_text
    from adacov.tools.ops.bus import check_tool_certificates

    try:
        settings, cfg = router_config(args)
    except (zenoh.ZError, OSError, ValueError) as exc:
        print(f"config error: {exc}", file=sys.stderr)
        return 2
    warn_if_insecure(settings, "router")
    if settings.security is not None:
        check_tool_certificates(settings.security, ("router",))  # exit 3 naming the file
    try:
        session_cm = zenoh.open(cfg)
    except zenoh.ZError as exc:  # most often: the port is taken
        print(f"router: cannot open zenoh: {zenoh_error_text(exc)}", file=sys.stderr)
        return 3
    with session_cm as session:
        endpoints = configured_endpoints(cfg, "listen")
        # the demo and the tests wait for this line before starting daemons
        print(f"router {session.info.zid()} listening on {' '.join(endpoints)}", flush=True)
        stop.wait()  # the signal handler sets it (lock waits are interruptible on POSIX)
    print("router: stopped", flush=True)
    return 0
