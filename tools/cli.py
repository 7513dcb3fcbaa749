"""The ``adacov`` command: one subcommand per module under tools/ (or runtime/ for the daemon).

Each subcommand module defines ``add_arguments(parser)`` and ``run(args) -> int`` and keeps heavy
imports (numpy, zenoh, matplotlib) inside ``run`` so that ``adacov --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": (
        "adacov.tools.demo.command",
        "run a loopback fleet of daemons over zenoh on 127.0.0.1 and plot it",
    ),
    "sim": (
        "adacov.tools.sim.command",
        "simulate a scenario in lock-step through the per-robot code",
    ),
    "sweep": (
        "adacov.tools.sweep.command",
        "a grid of scenario parameters x seeds in parallel (resumable), one CSV table and plots",
    ),
    "daemon": ("adacov.runtime.daemon", "run one robot's onboard daemon (what systemd starts)"),
    "router": ("adacov.tools.ops.router", "run a zenoh router for a base station or a laptop"),
    "monitor": ("adacov.tools.ops.monitor", "live terminal view of the fleet"),
    "fleet": (
        "adacov.tools.ops.fleet",
        "send start/pause/stop/estop/clear to the fleet and wait for it",
    ),
    "record": ("adacov.tools.record.command", "record every state message to an MCAP file"),
    "plot": ("adacov.tools.plots.command", "plot a run (MCAP recording or sim/demo output folder)"),
    "probe": ("adacov.tools.ops.probe", "bring-up check of a base or light sensor"),
    "arcos-emulator": (
        "adacov.tools.ops.arcos_emulator",
        "a fake P3-AT speaking ARCOS on a pty or TCP",
    ),
    "bench": (
        "adacov.tools.bench.command",
        "benchmarks: tick cost, centroid accuracy, parser, fleet",
    ),
    "netlab": (
        "adacov.tools.netlab.command",
        "network namespaces joined by a relay that loses, delays and partitions",
    ),
    "certs": (
        "adacov.tools.ops.certs",
        "the fleet's certificate authority: init, robot, operator, observer, router, check",
    ),
    "config": (
        "adacov.tools.ops.configs",
        "list the shipped configs, print one to copy and edit, or show robots' zenoh ids",
    ),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="adacov",
        description="Adaptive decentralized coverage control for Pioneer 3-AT fleets "
        "(Luna, Fierro, Abdallah, Wood, CDC 2010).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:  # a half-installed tree should still show the rest
            p.set_defaults(_unavailable=f"{name}: not available ({exc})")
            continue
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def one_line_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    line: str | None = None,
) -> str:
    """A warning as one ``warning: ...`` line, without the source line Python adds."""
    return "warning: " + " ".join(str(message).split()) + "\n"


def main(argv: list[str] | None = None) -> int:
    import warnings

    warnings.formatwarning = one_line_warning
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    if getattr(args, "_unavailable", None):
        print(args._unavailable, file=sys.stderr)
        return 2
    from adacov.tools.guard import guarded

    return guarded(args.command, lambda: args._run(args))


if __name__ == "__main__":
    sys.exit(main())
