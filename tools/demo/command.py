"""``adacov demo``: a router and N loopback daemons on 127.0.0.1, the lab scenario in one minute.

The lab of section V compressed in time: the light moves from (1.2, 1.6) to (3.5, 5.0) at half the
run (30 s of 60 s instead of 108 s of 200 s), and the speed limits are raised (0.8 m/s,
2.5 rad/s instead of a P3-AT's 0.4 m/s, 1.5 rad/s) so the fleet settles before and after the
switch. Shows a live table, then writes DIR/summary.json (the fields of ``adacov sim``), the
trace and the plots. Ctrl-C stops every robot (SIGTERM to each daemon) and still writes them.
"""

from __future__ import annotations

import argparse
import json
import math
import threading
import time
from pathlib import Path
from typing import Any

from adacov.runtime.signals import StopSignals

#: time compression of the lab scenario (documented in the module docstring and the README)
DEMO_V_MAX_M_S = 0.8
DEMO_OMEGA_MAX_RAD_S = 2.5
#: the router's port when it is free: the operator tools' default endpoint (tools/ops/bus.py)
DEFAULT_ROUTER_PORT = 7447


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robots", type=int, default=4, help="number of daemons (default 4)")
    parser.add_argument("--duration", type=float, default=60.0, help="seconds (default 60)")
    parser.add_argument(
        "--switch-at", type=float, default=None, help="light switch time, s (default duration/2)"
    )
    parser.add_argument("--out", type=Path, default=None, help="default runs/demo-<timestamp>")
    parser.add_argument("--no-tui", action="store_true", help="print a line every 5 s instead")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument(
        "--base",
        choices=("loopback", "emulator"),
        default="loopback",
        help="loopback drivers, or each daemon on its own adacov arcos-emulator over TCP with "
        "the field light (the ARCOS path; safety layer on)",
    )
    parser.add_argument(
        "--no-safety", action="store_true", help="with --base emulator: safety layer off"
    )
    parser.add_argument(
        "--insecure",
        action="store_true",
        help="plain TCP (default: mutual TLS with a CA made for this run in DIR/certs)",
    )


def run(args: argparse.Namespace) -> int:
    from adacov.tools.demo.fleet import Processes

    if args.robots < 1 or not args.duration > 0:
        print("config error: --robots must be >= 1 and --duration > 0")
        return 2
    switch_at = args.duration / 2 if args.switch_at is None else args.switch_at
    out = args.out or Path("runs") / time.strftime("demo-%Y%m%d-%H%M%S")
    stop = threading.Event()
    StopSignals(lambda _: stop.set()).install()  # for the process's life (runtime/signals.py)
    procs = Processes(out / "logs")
    try:
        return _run(args, out, switch_at, procs, stop)
    finally:
        codes = procs.stop_all(timeout_s=5.0)
        bad = {n: c for n, c in codes.items() if c != 0}
        if bad:
            print(f"processes that did not exit 0: {bad} (logs in {out / 'logs'})")


def _run(args: argparse.Namespace, out: Path, switch_at: float, procs: Any, stop: Any) -> int:
    from adacov.runtime.daemon_config import load_daemon_config
    from adacov.runtime.zenoh_bus import ZenohBus
    from adacov.runtime.zenoh_config import BusSettings
    from adacov.tools.demo import fleet as df
    from adacov.tools.demo.view import DemoView
    from adacov.tools.ops.observer import Observer
    from adacov.tools.ops.view import FleetView

    ports = df.free_ports(args.robots + 1)
    secure = not args.insecure
    if df.port_is_free(DEFAULT_ROUTER_PORT):  # where the tools look without flags
        ports[0] = DEFAULT_ROUTER_PORT
    router = df.endpoint(ports[0], secure=secure)
    ids = [f"loop-{i + 1}" for i in range(args.robots)]
    if secure:  # an ephemeral CA for this run: every robot, the router and our observer
        df.make_fleet_ca(out / "certs", "demo", ids)
    cfg = df.fleet_config(
        n=args.robots,
        ports=ports[1:],
        seeds=[router],
        fleet="demo",
        switch_at_s=switch_at,
        v_max_m_s=DEMO_V_MAX_M_S,
        omega_max_rad_s=DEMO_OMEGA_MAX_RAD_S,
        security={"dir": "certs"} if secure else None,
    )
    if args.base == "emulator":
        from adacov.tools.demo import emulated

        emu_ports = df.free_ports(args.robots)
        if not emulated.start_emulators(procs, cfg, emu_ports, out, stop):
            print(f"the ARCOS emulators did not start: see {out / 'logs'}")
            return 3
        safety = {"enabled": False} if args.no_safety else None
        cfg = emulated.over_emulators(cfg, emu_ports, safety)
    config = df.write_config(out / "fleet.yaml", cfg)
    daemon_cfg = load_daemon_config(config, ids[0])  # validates the generated file once
    procs.start("router", df.adacov_cmd("router", "--listen", router, "--config", str(config)))
    if not _wait_for_line(procs, "router", "listening on", 20.0, stop):
        print(f"the router did not start: see {out / 'logs' / 'router.log'}")
        return 3
    epoch = time.time()  # the light's time zero, shared by every daemon
    t_epoch = time.monotonic()
    for r in ids:
        procs.start(r, df.daemon_cmd(config, r, epoch=epoch))
    for line in tool_lines(router, config, secure):
        print(line, flush=True)
    security = df.member_security(out / "certs", "demo", "observer", ids) if secure else None
    bus = ZenohBus(BusSettings(mode="client", connect=(router,), security=security))
    print(f"bus: {'mutual TLS, access control' if secure else 'INSECURE plain TCP'}", flush=True)
    params = daemon_cfg.params
    fleet_view = FleetView(
        "demo", clock=time.monotonic, params=params, fingerprint=params.fingerprint(), keep=True
    )
    with Observer(bus, "demo", view=fleet_view) as obs:
        view = DemoView(obs, ids, t_epoch, args.duration, switch_at, procs)
        view.run(stop, tui=not args.no_tui)
        states = obs.since(t_epoch)
        nan = obs.rejected().get("nonfinite", 0)  # NaN or inf published by a daemon
    wall_s = time.monotonic() - t_epoch
    codes = procs.stop_all(timeout_s=5.0, names=ids)
    from adacov.tools.demo.summary import write_results

    rejected = fleet_rejected(states)
    summary = write_results(
        out, daemon_cfg, states, t_epoch, wall_s, rejected, nan, plots=not args.no_plots
    )
    if summary is not None:
        summary["base"] = args.base
        summary["safety"] = fleet_counts(states, "safety")
        summary["safety_layer"] = daemon_cfg.safety is not None
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print_summary(out, summary, codes)
    return 0


def tool_lines(router: str, config: Path, secure: bool) -> list[str]:
    """How to watch and stop this demo from another terminal: no flags when the router is on
    the tools' default endpoint over plain TCP (the tools find the one fleet on the bus), else
    the flags that reach it (the fleet file carries the endpoints and the certificates)."""
    from adacov.tools.ops.bus import DEFAULT_ENDPOINT

    if secure:
        flags = f" --config {config}"
    elif router == DEFAULT_ENDPOINT:
        flags = ""
    else:
        flags = f" --connect {router}"
    return [f"watch it:  adacov monitor{flags}", f"stop it:   adacov fleet estop{flags}"]


def fleet_rejected(states: list[tuple[float, float, Any]]) -> dict[str, int]:
    """Sum over robots of the rejected-message counts in each one's last state."""
    return fleet_counts(states, "rejected")


def fleet_counts(states: list[tuple[float, float, Any]], name: str) -> dict[str, int]:
    """Sum over robots of a counter field (``rejected``, ``safety``) of each one's last state."""
    last: dict[str, Any] = {}
    for _, _, msg in states:
        last[msg.robot] = msg
    total: dict[str, int] = {}
    for msg in last.values():
        for reason, count in getattr(msg, name).items():
            total[reason] = total.get(reason, 0) + count
    return total


def print_summary(out: Path, summary: dict[str, Any] | None, codes: dict[str, int]) -> None:
    clean = all(c == 0 for c in codes.values())
    print(f"daemons stopped {'cleanly' if clean else f'with exit codes {codes}'}")
    if summary is None:
        return
    ratio = summary["H_ratio"]
    settle = ", ".join("never" if s is None else f"{s:.1f} s" for s in summary["settle_times_s"])
    print(
        f"{summary['robots']} robots, {summary['duration_s']:.1f} s: rho_bar "
        f"{summary['rho_bar_final']:.3f} m, H/H_lloyd {ratio:.3f}, c_a {summary['c_a_final']:.2e}, "
        f"prediction error {summary['prediction_error_final']:.2e}, settled after each switch in "
        f"{settle or 'n/a'}, closest two robots {summary.get('min_separation_m', math.nan):.2f} m"
        + (f", safety {summary['safety']}" if summary.get("safety") else "")
    )
    print(f"wrote {out}/summary.json, trace.npz, *.png, logs/")


def _wait_for_line(procs: Any, name: str, text: str, timeout_s: float, stop: Any) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not stop.is_set():
        if text in procs.log_text(name):
            return True
        if procs.procs[name].poll() is not None:
            return False
        time.sleep(0.05)
    return False
