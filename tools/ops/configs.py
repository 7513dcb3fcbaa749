"""``adacov config list|show NAME|zids FILE…``: the configs shipped with the package, to copy out
and edit, and the zenoh ids robot files give their daemons.

``adacov config show p3at-1 > /etc/adacov/p3at-1.yaml`` is how a lab starts a robot's config;
``show`` prints the file byte for byte, so the copy is exactly what the package ships. ``zids``
prints each robot's zenoh id and the robots it should dial (each pair by the greater id, as gossip
dials: docs/protocol.md), for a lab writing its own ``connect`` lists.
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
    zids = sub.add_parser(
        "zids", help="each robot's zenoh id and whom it should dial (one dial per pair)"
    )
    zids.add_argument("files", nargs="+", metavar="FILE", help="robot or fleet YAML files")


def run(args: argparse.Namespace) -> int:
    from adacov.runtime.config import ConfigError, shipped_config, shipped_configs

    if args.action == "zids":
        return print_zids(args.files)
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


def print_zids(files: list[str]) -> int:
    """One line per robot of ``files``: id, zenoh id, and the robots (of these files) whose id is
    lower, which it should dial."""
    from adacov.runtime.config import ConfigError, load_yaml
    from adacov.runtime.daemon_config import fleet_roster, load_daemon_config
    from adacov.runtime.zenoh_config import zid_order

    zids: dict[str, str] = {}
    try:
        for f in files:
            for robot in fleet_roster(load_yaml(f)) or (None,):
                cfg = load_daemon_config(f, robot)
                assert cfg.bus.zid is not None  # a robot's bus always has one
                zids[cfg.robot_id] = cfg.bus.zid
    except ConfigError as exc:
        print(f"config error: {exc}", file=sys.stderr)
        return 2
    width = max(map(len, zids))
    for robot, zid in zids.items():
        lower = [r for r, z in zids.items() if zid_order(z) < zid_order(zid)]
        print(f"{robot:<{width}}  {zid}  dials: {', '.join(lower) or '(none: it is dialled)'}")
    return 0
