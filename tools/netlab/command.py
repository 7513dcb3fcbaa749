"""``adacov netlab up|down|impair|partition|heal|status|exec``: the network lab by hand.

``up`` builds the namespaces and runs the relay in the foreground until Ctrl-C or SIGTERM, then
deletes them; the other subcommands talk to that relay (``--name`` picks the lab).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
from typing import Any

from adacov.runtime.signals import StopSignals

DEFAULT_NAME = "netlab"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    up = sub.add_parser("up", help="make the namespaces and run the relay until Ctrl-C")
    up.add_argument("--sides", default="a,b,tools", help="comma-separated (default a,b,tools)")
    up.add_argument("--seed", type=int, default=None, help="seed of the loss and jitter draws")
    down = sub.add_parser("down", help="delete a lab left behind by a killed `up`")
    imp = sub.add_parser("impair", help="loss, delay, jitter on a path (default: every path)")
    imp.add_argument("--src", help="from this side only")
    imp.add_argument("--dst", help="to this side only")
    imp.add_argument("--both", action="store_true", help="also dst -> src")
    imp.add_argument("--loss", type=float, default=0.0, help="probability a frame is lost, 0-1")
    imp.add_argument("--delay-ms", type=float, default=0.0)
    imp.add_argument("--jitter-ms", type=float, default=0.0, help="uniform ± around the delay")
    part = sub.add_parser("partition", help="groups of sides that only reach each other")
    part.add_argument("groups", nargs="+", help="e.g. a,tools b")
    heal = sub.add_parser("heal", help="undo a partition")
    status = sub.add_parser("status", help="the relay's paths, partition and frame counts")
    status.add_argument("--json", action="store_true")
    exe = sub.add_parser("exec", help="run a command in a side's namespace")
    exe.add_argument("side")
    exe.add_argument("cmd", nargs=argparse.REMAINDER, help="-- COMMAND ARGS")
    for p in (up, down, imp, part, heal, status, exe):
        p.add_argument("--name", default=DEFAULT_NAME, help=f"lab name (default {DEFAULT_NAME})")


def run(args: argparse.Namespace) -> int:
    from adacov.tools.netlab.lab import NetLabError

    try:
        return int(ACTIONS[args.action](args))
    except NetLabError as exc:
        print(f"netlab: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:
        print(f"netlab: {exc}", file=sys.stderr)
        return 2


def _up(args: argparse.Namespace) -> int:
    from adacov.tools.netlab.lab import NetLab, netem_available, unavailable

    why = unavailable()
    if why is not None:
        print(f"netlab: {why}", file=sys.stderr)
        return 3
    sides = [s for s in args.sides.split(",") if s]
    stop = threading.Event()
    StopSignals(lambda _: stop.set()).install()  # for the process's life (runtime/signals.py)
    backend = "tc netem available, relay used" if netem_available() else "no netem: relay"
    with NetLab(args.name, sides, seed=args.seed) as lab:
        for s in sides:
            print(f"{s}: netns {lab.netns(s)}  {lab.address(s)}/24 on {lab.netns(s)}:nl0")
        print(f"{backend}; `adacov netlab exec --name {args.name} SIDE -- CMD`; Ctrl-C ends it")
        sys.stdout.flush()
        while not stop.wait(0.5):
            if lab.relay is not None and lab.relay.poll() is not None:
                print("netlab: the relay exited", file=sys.stderr)
                return 1
    return 0


def _down(args: argparse.Namespace) -> int:
    import shutil
    import subprocess

    from adacov.tools.netlab.lab import RUN_DIR

    names = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    gone = [n.split()[0] for n in names.splitlines() if n.startswith(f"{args.name}-")]
    for ns in gone:
        subprocess.run(["ip", "netns", "del", ns], check=False)
    shutil.rmtree(RUN_DIR / args.name, ignore_errors=True)
    print(f"deleted {len(gone)} namespace(s): {' '.join(gone) or '-'}")
    return 0


def _request(args: argparse.Namespace, **fields: Any) -> dict[str, Any]:
    from adacov.tools.netlab.lab import RUN_DIR, request

    return request(RUN_DIR / args.name / "control.sock", fields)


def _impair(args: argparse.Namespace) -> int:
    fields = {"loss": args.loss, "delay_ms": args.delay_ms, "jitter_ms": args.jitter_ms}
    if args.both and not (args.src and args.dst):
        raise ValueError("--both needs --src and --dst")
    reply = _request(args, op="impair", src=args.src, dst=args.dst, **fields)
    if args.both:
        reply = _request(args, op="impair", src=args.dst, dst=args.src, **fields)
    return _print_status(reply, False)


def _partition(args: argparse.Namespace) -> int:
    groups = [[s for s in g.split(",") if s] for g in args.groups]
    return _print_status(_request(args, op="partition", groups=groups), False)


def _print_status(reply: dict[str, Any], as_json: bool) -> int:
    if as_json:
        print(json.dumps(reply))
        return 0
    print(f"default: {reply['default']}")
    for path, desc in reply["paths"].items():
        print(f"{path}: {desc}")
    part = reply["partition"]
    print("partition: " + ("none" if part is None else " | ".join(",".join(g) for g in part)))
    print("frames: " + ", ".join(f"{k} {v}" for k, v in sorted(reply["counts"].items())))
    return 0


def _exec(args: argparse.Namespace) -> int:
    cmd = args.cmd[1:] if args.cmd[:1] == ["--"] else args.cmd
    if not cmd:
        raise ValueError("exec: no command given (adacov netlab exec SIDE -- CMD)")
    os.execvp("ip", ["ip", "netns", "exec", f"{args.name}-{args.side}", *cmd])
    return 127  # not reached


ACTIONS = {
    "up": _up,
    "down": _down,
    "impair": _impair,
    "partition": _partition,
    "heal": lambda a: _print_status(_request(a, op="heal"), False),
    "status": lambda a: _print_status(_request(a, op="status"), a.json),
    "exec": _exec,
}
