"""``adacov arcos-emulator``: a fake P3-AT speaking ARCOS on a pseudo-terminal or a TCP port.

``--pty`` prints the slave path (one line on stdout, flushed) for the client's ``port:``;
``--tcp 127.0.0.1:8101`` prints the pyserial URL. SIGTERM or Ctrl-C stops it cleanly.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

from adacov.runtime.signals import StopSignals


def _host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host or "127.0.0.1", int(port)


def _rate(text: str) -> float:
    value = float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"a rate is between 0 and 1, got {text}")
    return value


def _floats(n: int) -> Any:
    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(v) for v in text.split(","))
        except ValueError:
            values = ()
        if len(values) != n or not all(math.isfinite(v) for v in values):
            raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got {text!r}")
        return values

    return parse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--pty", action="store_true", help="serve on a new pseudo-terminal")
    where.add_argument(
        "--tcp", type=_host_port, metavar="HOST:PORT", help="serve on TCP, e.g. 127.0.0.1:8101"
    )
    parser.add_argument(
        "--link",
        metavar="PATH",
        help="with --pty: make PATH a symlink to the slave (a stable name)",
    )
    parser.add_argument("--name", default="adacov-emu", help="robot name in the SYNC2 reply")
    parser.add_argument(
        "--subclass", default="p3at-sh", choices=("p3at-sh", "p3at"), help="robot subclass"
    )
    parser.add_argument("--drop", type=_rate, default=0.0, metavar="R", help="drop rate (0-1)")
    parser.add_argument(
        "--corrupt", type=_rate, default=0.0, metavar="R", help="corrupt rate of outgoing packets"
    )
    parser.add_argument("--delay", type=float, default=0.0, metavar="S", help="added latency, s")
    parser.add_argument("--seed", type=int, default=0, help="seed of the fault injector")
    parser.add_argument("--sonar", action="store_true", help="sonar on at OPEN (16 × 5000 mm)")
    parser.add_argument("--battery", type=float, default=13.0, metavar="V", help="battery volts")
    parser.add_argument(
        "--odometry",
        choices=("keep", "reset"),
        default="keep",
        help="at OPEN keep the odometry of the last session (a robot whose power stayed on; "
        "default) or reset it to zero (as some robot servers do)",
    )
    world = parser.add_argument_group("world (walls, other robots, sonar echoes, stalls)")
    room = world.add_mutually_exclusive_group()
    room.add_argument(
        "--room", type=_floats(4), metavar="X0,Y0,X1,Y1", help="a rectangular room, metres"
    )
    room.add_argument(
        "--region", metavar="CONFIG", help="the room is coverage.region of this YAML config"
    )
    world.add_argument(
        "--pose", type=_floats(3), default=(0.0, 0.0, 0.0), metavar="X,Y,TH",
        help="world pose at power-up (where odometry is 0; a robot's odom_origin)",
    )  # fmt: skip
    world.add_argument(
        "--world", metavar="DIR",
        help="share poses with the other emulators given the same directory (collisions, sonar)",
    )  # fmt: skip
    world.add_argument(
        "--radius", type=float, default=0.3, metavar="M", help="the robot's disc (default 0.3 m)"
    )
    world.add_argument(
        "--stall-at", type=float, metavar="S", help="jam the wheels S s after the first OPEN"
    )
    world.add_argument(
        "--stall-for", type=float, default=1.0, metavar="S", help="for S s (default 1)"
    )
    parser.add_argument(
        "--stats", type=float, default=0.0, metavar="S", help="print counters to stderr every S s"
    )


def run(args: argparse.Namespace) -> int:
    from adacov.drivers.arcos.emulator import PtyServer, TcpServer

    if args.delay < 0:
        print("arcos-emulator: --delay must be >= 0", file=sys.stderr)
        return 2
    try:
        world = _world(args)
    except ValueError as exc:
        print(f"arcos-emulator: {exc}", file=sys.stderr)
        return 2
    kwargs: dict[str, Any] = dict(
        name=args.name,
        subclass=args.subclass,
        drop_rate=args.drop,
        corrupt_rate=args.corrupt,
        delay_s=args.delay,
        seed=args.seed,
        sonar=args.sonar,
        battery_v=args.battery,
        odometry_at_open=args.odometry,
        origin=args.pose,
        world=world,
        stall_at_s=args.stall_at,
        stall_for_s=args.stall_for,
    )
    # handlers first: a client may signal us as soon as the path or URL is printed
    done = threading.Event()

    StopSignals(lambda _: done.set()).install()  # for the process's life (runtime/signals.py)
    server: PtyServer | TcpServer
    try:
        server = PtyServer(**kwargs) if args.pty else TcpServer(*args.tcp, **kwargs)
        if args.world and world is not None:
            from adacov.drivers.arcos.emulator_world import SharedPoses

            server.shared = SharedPoses(args.world, f"{args.name}-{os.getpid()}")
        server.start()
    except OSError as exc:
        print(f"arcos-emulator: cannot serve: {exc}", file=sys.stderr)
        return 1
    if isinstance(server, PtyServer):
        if args.link:
            try:
                _link(server.path, Path(args.link))
            except OSError as exc:
                server.stop()
                print(f"arcos-emulator: cannot link {args.link}: {exc}", file=sys.stderr)
                return 1
        print(server.path, flush=True)
    else:
        print(server.url, flush=True)
    try:
        while not done.wait(args.stats or 1.0):
            if args.stats:
                with server.lock:
                    stats = dict(server.emulator.stats, state=server.emulator.state)
                print(json.dumps({"t": round(time.monotonic(), 3), **stats}), file=sys.stderr)
    finally:
        server.stop()
        if args.pty and args.link and Path(args.link).is_symlink():
            Path(args.link).unlink()
    return 0


def _world(args: argparse.Namespace) -> Any:
    """The World of --room/--region/--world/--radius, or None (an open floor)."""
    from adacov.drivers.arcos.emulator_world import World

    if not args.radius > 0 or (args.stall_for is not None and not args.stall_for > 0):
        raise ValueError("--radius and --stall-for must be > 0")
    room: list[tuple[float, float]] | None = None
    if args.room is not None:
        x0, y0, x1, y1 = args.room
        if not (x0 < x1 and y0 < y1):
            raise ValueError("--room must be X0,Y0,X1,Y1 with X0 < X1 and Y0 < Y1")
        room = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    elif args.region is not None:
        from adacov.runtime.config import ConfigError, load_yaml, points

        try:
            raw = load_yaml(args.region)
            room = points((raw.get("coverage") or {}).get("region"), "coverage.region", min_count=3)
        except ConfigError as exc:
            raise ValueError(f"--region: {exc}") from exc
    if room is None and args.world is None:
        return None
    return World(room, radius_m=args.radius)


def _link(target: str, link: Path) -> None:
    """Point ``link`` at the pty; an old symlink is replaced, anything else is left alone."""
    if link.is_symlink():
        link.unlink()
    elif link.exists():
        raise OSError(f"{link} exists and is not a symlink")
    link.symlink_to(target)
