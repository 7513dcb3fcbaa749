"""``adacov probe``: bring-up check of a base or a light sensor through the driver registry.

``probe base`` prints identity, CONFIG limits, battery, motor state, flags and the pose before and
after an optional motion; ``probe light`` samples a light sensor. Nothing answering exits 3.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from collections.abc import Callable
from types import FrameType
from typing import Any

from adacov.drivers.base import wrap_angle

EXIT_CONFIG = 2
EXIT_NO_ANSWER = 3
FIRST_READ_S = 2.0  # how long to wait for the first odometry once open
STOP_WAIT_S = 3.0  # how long to wait for the base to stand still after the motion
_IDENTITY = ("name", "class", "subclass")
TICK_S = 0.1  # drive() refresh period during the motion (the ARCOS client's dead-man is 0.5 s)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="what", metavar="{base,light}", required=True)
    base = sub.add_parser("base", help="probe a mobile base (ARCOS P3-AT, loopback, ...)")
    base.add_argument("--port", required=True, help="pyserial URL: /dev/ttyUSB0, socket://h:8101")
    base.add_argument("--driver", default="arcos", help="base driver name (default arcos)")
    base.add_argument("--baudrate", type=int, default=9600, help="serial baud rate")
    base.add_argument("--drive", type=float, default=0.0, metavar="V_M_S", help="forward m/s")
    base.add_argument("--turn", type=float, default=0.0, metavar="W_RAD_S", help="turn rate rad/s")
    base.add_argument("--seconds", type=float, default=2.0, metavar="S", help="motion duration")
    base.add_argument("--timeout", type=float, default=5.0, metavar="S", help="connect timeout")
    base.add_argument("--json", action="store_true", help="print one JSON object")
    light = sub.add_parser("light", help="probe a light sensor (Phidgets 1127/1143/LUX1000)")
    light.add_argument("--driver", default="phidgets", help="light driver name")
    light.add_argument("--model", default="1127", help="1127, 1143 or lux1000")
    light.add_argument("--serial", type=int, default=-1, metavar="N", help="device serial number")
    light.add_argument("--channel", type=int, default=0, metavar="C", help="channel index")
    light.add_argument("--hub-port", type=int, default=-1, metavar="P", help="VINT hub port")
    light.add_argument("--seconds", type=float, default=1.0, metavar="S", help="sampling time")
    light.add_argument("--timeout", type=float, default=5.0, metavar="S", help="attach timeout")
    light.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    from adacov.drivers.base import DriverError
    from adacov.runtime.config import ConfigError

    previous = signal.signal(signal.SIGTERM, _interrupt)  # SIGTERM stops the motion like Ctrl-C
    try:
        driver = _build(args)
        report = _probe(args, driver)
    except (ConfigError, ValueError, TypeError) as exc:
        print(f"probe: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except DriverError as exc:
        where = args.port if args.what == "base" else f"the {args.driver} {args.what} sensor"
        print(f"probe: nothing answers on {where}: {exc}", file=sys.stderr)
        return EXIT_NO_ANSWER
    except KeyboardInterrupt:
        print("probe: interrupted (the base was stopped)", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(json.dumps(report, indent=2) if args.json else format_report(report))
    return 0


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def _build(args: argparse.Namespace) -> Any:
    """Validate the options against the chosen driver, as a config file would, and build it."""
    from adacov.runtime.config import ConfigError, driver_options, driver_spec, string

    if args.what == "base":
        wanted: dict[str, Any] = {
            "port": args.port, "baudrate": args.baudrate, "connect_timeout_s": args.timeout,
        }  # fmt: skip
    else:
        wanted = {"model": args.model, "serial_number": args.serial, "channel": args.channel,
                  "hub_port": args.hub_port, "attach_timeout_s": args.timeout}  # fmt: skip
    from adacov import drivers

    path = f"probe.{args.what}"
    string({"driver": args.driver}, "driver", path, choices=drivers.available(args.what))
    try:
        options = driver_options(drivers.resolve(args.what, args.driver))
    except drivers.DriverUnavailable as exc:
        raise ConfigError(f"{path}.driver", str(exc)) from exc
    spec = {"driver": args.driver, **{k: v for k, v in wanted.items() if k in options}}
    cls, kwargs = driver_spec(args.what, spec, path)
    return cls(**kwargs)


def _probe(args: argparse.Namespace, driver: Any) -> dict[str, Any]:
    if args.what == "base":
        report = probe_base(driver, v_m_s=args.drive, omega_rad_s=args.turn, seconds=args.seconds)
        report["port"] = args.port
    else:
        report = probe_light(driver, seconds=args.seconds)
    report["driver"] = args.driver
    return report


def probe_base(
    base: Any,
    *,
    v_m_s: float = 0.0,
    omega_rad_s: float = 0.0,
    seconds: float = 2.0,
    sleep: Callable[[float], None] = time.sleep,
    clock: Callable[[], float] = time.monotonic,
) -> dict[str, Any]:
    """Open ``base``, report its state, optionally drive it, stop it and close it."""
    with base:
        before = _first_read(base, sleep, clock)
        report: dict[str, Any] = {"kind": "base", **_base_state(base), "pose_before": _pose(before)}
        after, motion = before, None
        if v_m_s or omega_rad_s:
            peak_v = peak_w = 0.0
            end = clock() + seconds
            try:
                while clock() < end:
                    base.drive(v_m_s, omega_rad_s)
                    sleep(TICK_S)
                    odo = base.read()
                    peak_v, peak_w = max(peak_v, abs(odo.v_m_s)), max(peak_w, abs(odo.omega_rad_s))
            finally:
                base.stop()
            after = _wait_still(base, sleep, clock)
            motion = {
                "v_m_s": v_m_s, "omega_rad_s": omega_rad_s, "seconds": seconds,
                "distance_m": math.hypot(after.x_m - before.x_m, after.y_m - before.y_m),
                "turned_rad": wrap_angle(after.heading_rad - before.heading_rad),
                "peak_v_m_s": peak_v, "peak_omega_rad_s": peak_w,
            }  # fmt: skip
        report.update(_base_state(base), pose_after=_pose(after), motion=motion)
    return report


def _first_read(base: Any, sleep: Callable[[float], None], clock: Callable[[], float]) -> Any:
    from adacov.drivers.base import DriverTimeout

    end = clock() + FIRST_READ_S
    while True:
        try:
            return base.read()
        except DriverTimeout:
            if clock() > end:
                raise
            sleep(0.05)


def _wait_still(base: Any, sleep: Callable[[float], None], clock: Callable[[], float]) -> Any:
    end = clock() + STOP_WAIT_S
    odo = base.read()
    while (abs(odo.v_m_s) > 1e-3 or abs(odo.omega_rad_s) > 1e-3) and clock() < end:
        sleep(TICK_S)
        odo = base.read()
    return odo


def _base_state(base: Any) -> dict[str, Any]:
    """What the driver exposes beyond odometry (ArcosBase: identity, CONFIG limits, flags)."""
    odo = base.read()
    status = getattr(base, "status", None)  # ArcosBase.status: an ArcosState
    ident = getattr(status, "identity", None)
    bumpers = getattr(status, "bumpers", odo.bumpers)
    front, rear = bumpers if isinstance(bumpers, tuple) else (bumpers, 0)
    sonar = getattr(status, "sonar_mm", {}) or {}
    battery = getattr(status, "battery_v", odo.battery_v)
    return {
        "identity": None if ident is None else dict(zip(_IDENTITY, ident, strict=True)),
        "limits": _jsonable(getattr(base, "limits", {})),
        "battery_v": None if battery is None or math.isnan(battery) else battery,
        "motors_enabled": bool(getattr(status, "motors_enabled", odo.motors_enabled)),
        "stall": bool(getattr(status, "stall", odo.stall)),
        "bumpers": {"front": int(front), "rear": int(rear)},
        "sonar_mm": {str(k): v for k, v in sorted(sonar.items())},
    }


def probe_light(
    sensor: Any, *, seconds: float = 1.0, sleep: Callable[[float], None] = time.sleep
) -> dict[str, Any]:
    """Open ``sensor``, read it every 0.1 s for ``seconds``, close it; DriverTimeout if silent."""
    from adacov.drivers.base import DriverTimeout

    lux: list[float] = []
    stale = 0
    last_error = ""
    samples = max(0, round(seconds / TICK_S)) + 1  # at 0, 0.1, ..., seconds
    with sensor:
        for i in range(samples):
            if i:
                sleep(TICK_S)
            try:
                lux.append(sensor.read().lux)
            except DriverTimeout as exc:
                stale += 1
                last_error = str(exc)
    if not lux:
        raise DriverTimeout(f"attached but no reading in {seconds:g} s ({last_error})")
    return {
        "kind": "light",
        "model": getattr(sensor, "model", None),
        "readings": len(lux),
        "stale": stale,
        "lux": {"min": min(lux), "mean": sum(lux) / len(lux), "max": max(lux), "last": lux[-1]},
    }


def format_report(r: dict[str, Any]) -> str:
    if r["kind"] == "light":
        lx = r["lux"]
        return (
            f"light sensor {r['driver']} model {r['model']}: {r['readings']} readings, "
            f"{r['stale']} stale\n  lux min {lx['min']:.1f}  mean {lx['mean']:.1f}  "
            f"max {lx['max']:.1f}  last {lx['last']:.1f}"
        )
    ident = r["identity"]
    lines = [
        f"base {r['driver']} on {r['port']}",
        "  identity   (not reported by this driver)"
        if ident is None
        else f"  identity   name {ident['name']!r}  class {ident['class']!r}  "
        f"subclass {ident['subclass']!r}",
        f"  battery    {r['battery_v']} V    motors {'enabled' if r['motors_enabled'] else 'off'}",
        f"  stall      {r['stall']}    bumpers front {r['bumpers']['front']:#x} "
        f"rear {r['bumpers']['rear']:#x}    sonar {len(r['sonar_mm'])} ranges",
        "  limits     " + ", ".join(f"{k} {v}" for k, v in r["limits"].items()),
        f"  pose       before {_fmt_pose(r['pose_before'])}  after {_fmt_pose(r['pose_after'])}",
    ]
    m = r["motion"]
    if m:
        lines.append(
            f"  motion     {m['v_m_s']} m/s, {m['omega_rad_s']} rad/s for {m['seconds']} s: "
            f"moved {m['distance_m']:.3f} m, turned {math.degrees(m['turned_rad']):.1f} deg, "
            f"peak {m['peak_v_m_s']:.3f} m/s {m['peak_omega_rad_s']:.3f} rad/s"
        )
    if m and not r["motors_enabled"]:
        lines.append("  warning    the motors are disabled: the base cannot move")
    return "\n".join(lines)


def _pose(odo: Any) -> dict[str, float]:
    return {"x_m": odo.x_m, "y_m": odo.y_m, "heading_rad": odo.heading_rad}


def _fmt_pose(p: dict[str, float]) -> str:
    return f"({p['x_m']:.3f} m, {p['y_m']:.3f} m, {math.degrees(p['heading_rad']):.1f} deg)"


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    return {str(k): v for k, v in d.items() if v is None or isinstance(v, bool | int | float | str)}
