"""``adacov config list|show NAME``: the configs shipped with the package, to copy out and edit.

``adacov config show p3at-1 > /etc/adacov/p3at-1.yaml`` is how a lab starts a robot's config;
``show`` prints the file byte for byte, so the copy is exactly what the package ships.
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    sub.add_parser("list", help="every shipped config: kind, name and where it is installed")
    show = sub.add_parser("show", help="print one shipped config to stdout")
    show.add_argument(
        "name", help="a name from `adacov config list` (paper, p3at-1, robot.json5, …)"
    )


def run(args: argparse.Namespace) -> int:
    from adacov.runtime.config import ConfigError, shipped_config, shipped_configs

    if args.action == "list":
        rows = shipped_configs()
        width = max(len(f"{kind}/{name}") for kind, name, _ in rows)
        for kind, name, path in rows:
            print(f"{kind + '/' + name:<{width}}  {path}")
        return 0
    try:
        path = shipped_config(args.name)
    except ConfigError as exc:
        print(f"config error: {exc}", file=sys.stderr)
        return 2
    sys.stdout.buffer.write(path.read_bytes())
    sys.stdout.flush()
    return 0
