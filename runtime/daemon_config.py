"""The daemon's config file: schema, fleet files, validation of every section before any I/O.

A robot file is one robot; a fleet file adds ``robots: {id: {overrides}}`` deep-merged over the
rest, one chosen with ``--robot``. Every error is a ConfigError naming its key path (exit 2).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from adacov.drivers.base import BaseDriver, LightSensor
from adacov.runtime.assembly import check_pairing
from adacov.runtime.config import (
    ConfigError,
    boolean,
    check_keys,
    driver_spec,
    join,
    load_yaml,
    number,
    points,
    real,
    section,
    string,
)
from adacov.runtime.config import integer as config_integer
from adacov.runtime.coverage.params import CoverageParams
from adacov.runtime.coverage_config import parse_coverage
from adacov.runtime.messages import valid_id
from adacov.runtime.safety import SafetyParams
from adacov.runtime.safety_config import safety_from_config
from adacov.runtime.spacing import P3AT_RADIUS_M, check_spacing, fleet_starts
from adacov.runtime.zenoh_config import BusSettings

TOP_KEYS = (
    "fleet", "robot", "coverage", "truth", "base", "light", "bus", "daemon", "safety", "robots",
)  # fmt: skip
ROBOT_KEYS = ("id", "odom_origin", "lux_per_unit", "radius_m", "light_full_scale_lux")
MAX_QUORUM = 1000  # far above any fleet this runtime is meant for
DAEMON_KEYS = (
    "autostart",
    "stale_after_s",
    "peer_hold_s",
    "odom_max_age_s",
    "overrun_limit_s",
    "peer_loss_hold",
    "fault_exit_s",
    "phase_ms",
    "first_odom_timeout_s",
    "resume_after_s",
    "hold_limit_s",
    "link_exit_s",
    "quorum",
    "shortfall_ratio",
    "shortfall_floor_ratio",
    "shortfall_after_s",
    "suspect_after_s",
)


#: a safety time limit (staleness, odometry age, overrun) longer than this is no limit at all
MAX_LIMIT_S = 60.0
MAX_FAULT_EXIT_S = 3600.0
MAX_LUX_PER_UNIT = 1e6  # the 1127 reads 0-1000 lux; a density unit of 1e6 lux is a typo
MAX_HEADING_RAD = 4 * math.pi


def _seconds(
    mapping: Mapping[str, Any], key: str, path: str, default: float, hi: float = MAX_LIMIT_S
) -> float:
    return number(mapping, key, path, default, lo=0.0, hi=hi, strict_lo=True)


@dataclass(frozen=True)
class DaemonOptions:
    """``daemon:`` — safety limits and start-up behaviour (docs/safety.md)."""

    autostart: bool = False  # drive without waiting for the operator's ``start``
    # a peer whose last state is older is not used; 5 s rides out most stalls of TCP on a lossy
    # radio (docs/protocol.md, "Lossy links")
    stale_after_s: float = 5.0
    # a peer older than stale_after_s whose liveliness token lives stays, with its last state and
    # its age, up to this (the safety layer widens it by its possible motion since)
    peer_hold_s: float = 15.0
    odom_max_age_s: float = 0.5  # older odometry holds the motors (judged only in Robot)
    overrun_limit_s: float = 0.5  # a tick starting this much later than due holds
    peer_loss_hold: bool = True  # hold position when every peer seen so far is gone
    fault_exit_s: float = 5.0  # ticks failing this long: exit 4 so systemd restarts us
    suspect_after_s: float = 5.0  # a peer disagreeing this long is reported as a suspect
    # where in the control period this robot ticks, on the wall clock (None: when it started);
    # a fleet file gives robot k of n the slot k * period / n unless the file sets it
    phase_ms: float | None = None
    # supervision (docs/safety.md "Holds and faults")
    first_odom_timeout_s: float = 10.0  # no odometry this long after open: exit 3
    resume_after_s: float = 1.0  # a transient hold ends after this long of fresh data
    hold_limit_s: float = 10.0  # a transient hold lasting this long latches a fault
    link_exit_s: float = 30.0  # the base's link down this long: exit 4
    quorum: int = 0  # distinct peers seen before the first motion (fleet file: 1 by default)
    # commanded vs achieved velocity (runtime/shortfall.py)
    shortfall_ratio: float = 0.8  # achieved below this fraction of the command is short
    shortfall_floor_ratio: float = 0.25  # ... but below this it is a stall, not a limit
    shortfall_after_s: float = 2.0  # short this long: the steering adopts the achieved limit

    @classmethod
    def from_config(
        cls,
        mapping: Mapping[str, Any],
        path: str = "daemon",
        *,
        period_ms: float = 100.0,
        default_phase_ms: float | None = None,
        default_quorum: int = 0,
    ) -> DaemonOptions:
        check_keys(mapping, DAEMON_KEYS, path)
        phase = mapping.get("phase_ms", default_phase_ms)
        if phase is not None:
            if isinstance(phase, bool) or not isinstance(phase, int | float):
                raise ConfigError(
                    join(path, "phase_ms"), f"must be a number or null, got {phase!r}"
                )
            if not 0.0 <= phase < period_ms:
                raise ConfigError(
                    join(path, "phase_ms"), f"must be in [0, {period_ms:g}) ms, got {phase!r}"
                )
            phase = float(phase)
        stale = _seconds(mapping, "stale_after_s", path, 5.0)
        hold = _seconds(mapping, "peer_hold_s", path, max(15.0, stale))
        if hold < stale:
            raise ConfigError(
                join(path, "peer_hold_s"), f"must be >= stale_after_s ({stale:g}), got {hold:g}"
            )
        return cls(
            phase_ms=phase,
            autostart=boolean(mapping, "autostart", path, False),
            stale_after_s=stale,
            peer_hold_s=hold,
            odom_max_age_s=_seconds(mapping, "odom_max_age_s", path, 0.5),
            overrun_limit_s=_seconds(mapping, "overrun_limit_s", path, 0.5),
            peer_loss_hold=boolean(mapping, "peer_loss_hold", path, True),
            fault_exit_s=_seconds(mapping, "fault_exit_s", path, 5.0, hi=MAX_FAULT_EXIT_S),
            **_supervision(mapping, path, default_quorum),
            suspect_after_s=_seconds(mapping, "suspect_after_s", path, 5.0),
        )


def _supervision(mapping: Mapping[str, Any], path: str, default_quorum: int) -> dict[str, Any]:
    """The hold, exit, quorum and shortfall settings, each range-checked."""

    def seconds(key: str, default: float, hi: float) -> float:
        return number(mapping, key, path, default, lo=0.0, strict_lo=True, hi=hi)

    def ratio(key: str, default: float) -> float:
        return number(mapping, key, path, default, lo=0.0, strict_lo=True, hi=1.0)

    out: dict[str, Any] = {
        "first_odom_timeout_s": seconds("first_odom_timeout_s", 10.0, 600.0),
        "resume_after_s": seconds("resume_after_s", 1.0, 60.0),
        "hold_limit_s": seconds("hold_limit_s", 10.0, 3600.0),
        "link_exit_s": seconds("link_exit_s", 30.0, 3600.0),
        "quorum": config_integer(mapping, "quorum", path, default_quorum, lo=0),
        "shortfall_ratio": ratio("shortfall_ratio", 0.8),
        "shortfall_floor_ratio": ratio("shortfall_floor_ratio", 0.25),
        "shortfall_after_s": seconds("shortfall_after_s", 2.0, 600.0),
    }
    if out["quorum"] > MAX_QUORUM:
        raise ConfigError(join(path, "quorum"), f"must be <= {MAX_QUORUM}, got {out['quorum']}")
    if out["shortfall_floor_ratio"] >= out["shortfall_ratio"]:
        raise ConfigError(
            join(path, "shortfall_floor_ratio"),
            f"must be below shortfall_ratio ({out['shortfall_ratio']})",
        )
    return out


@dataclass(frozen=True)
class DaemonConfig:
    """Everything the daemon needs, validated; ``base_cls(**base_kwargs)`` builds the driver."""

    source: Path
    fleet: str
    robot_id: str
    params: CoverageParams
    base_cls: type[BaseDriver]
    base_kwargs: dict[str, Any]
    light_cls: type[LightSensor]
    light_kwargs: dict[str, Any]
    bus: BusSettings
    options: DaemonOptions
    odom_origin: tuple[float, float, float]
    lux_per_unit: float
    radius_m: float  # a circle around the robot's footprint (spacing, the safety layer)
    safety: SafetyParams | None  # the safety layer under the coverage law; None: off
    truth: dict[str, Any] | None  # the loopback light's true density (runtime.truth)

    @property
    def loopback_light(self) -> bool:
        return "field" in getattr(self.light_cls, "INJECTED", ())


def deep_merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``over`` on top of ``base``; nested mappings merge, anything else replaces."""
    out = copy.deepcopy(dict(base))
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def select_robot(raw: Mapping[str, Any], robot: str | None) -> dict[str, Any]:
    """The mapping of one robot: a fleet file's entry merged over its shared part."""
    robots = raw.get("robots")
    if robots is None:
        data = dict(raw)
        if robot is not None:
            data["robot"] = {**section(raw, "robot", ""), "id": robot}
        return data
    if not isinstance(robots, Mapping) or not robots:
        raise ConfigError("robots", "must be a mapping of robot id -> overrides")
    if robot is None:
        raise ConfigError("robots", f"a fleet file: choose a robot with --robot ({_ids(robots)})")
    if robot not in robots:
        raise ConfigError(join("robots", robot), f"no such robot (one of {_ids(robots)})")
    over = robots[robot] or {}
    if not isinstance(over, Mapping):
        raise ConfigError(join("robots", robot), "must be a mapping of overrides")
    shared = {k: v for k, v in raw.items() if k != "robots"}
    data = deep_merge(shared, over)
    data["robot"] = {**section(data, "robot", ""), "id": robot}
    return data


def _ids(robots: Mapping[str, Any]) -> str:
    return ", ".join(map(str, robots))


def _pose(value: Any, path: str) -> tuple[float, float, float]:
    """[x_m, y_m, heading_rad]: a point in range (config.points) and a heading within 2 turns."""
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise ConfigError(path, f"must be [x_m, y_m, heading_rad], got {value!r}")
    ((x, y),) = points([value[:2]], path)
    heading = real(value[2], join(path, 2), lo=-MAX_HEADING_RAD, hi=MAX_HEADING_RAD)
    return (x, y, heading)


def load_daemon_config(path: str | Path, robot: str | None = None) -> DaemonConfig:
    """Read and validate a robot or fleet file. Opens no port, builds no session."""
    raw = load_yaml(path)
    check_keys(raw, TOP_KEYS, "")
    data = select_robot(raw, robot)
    fleet = string(data, "fleet", "")
    if not valid_id(fleet):
        raise ConfigError("fleet", f"must match [A-Za-z0-9_-]{{1,64}}, got {fleet!r}")
    rob = section(data, "robot", "", required=True)
    check_keys(rob, ROBOT_KEYS, "robot")
    robot_id = string(rob, "id", "robot")
    if not valid_id(robot_id):
        raise ConfigError("robot.id", f"must match [A-Za-z0-9_-]{{1,64}}, got {robot_id!r}")
    odom_origin = _pose(rob.get("odom_origin", [0.0, 0.0, 0.0]), "robot.odom_origin")
    lux_per_unit = number(
        rob, "lux_per_unit", "robot", 1.0, lo=0.0, hi=MAX_LUX_PER_UNIT, strict_lo=True
    )
    radius_m = number(rob, "radius_m", "robot", P3AT_RADIUS_M, lo=0.0, strict_lo=True, hi=5.0)
    if isinstance(raw.get("robots"), Mapping):
        starts = fleet_starts(raw["robots"], lambda rid: select_robot(raw, rid))
        check_spacing(starts, radius_m, "robot.radius_m")
    params = parse_coverage(section(data, "coverage", "", required=True), "coverage")
    _check_full_scale(rob, lux_per_unit, params)
    base_cls, base_kwargs = driver_spec("base", data.get("base"), "base")
    light_cls, light_kwargs = driver_spec("light", data.get("light"), "light")
    bus = BusSettings.from_config(
        section(data, "bus", ""),
        "bus",
        Path(path).parent,
        fleet=fleet,
        identity=robot_id,
        roster=fleet_roster(raw),
    )
    options = DaemonOptions.from_config(
        section(data, "daemon", ""),
        "daemon",
        period_ms=1000.0 * params.dt,
        default_phase_ms=fleet_slot_ms(raw, robot, 1000.0 * params.dt),
        default_quorum=1 if fleet_peers(raw, robot) else 0,
    )
    truth = _truth(data, light_cls, params)
    cfg = DaemonConfig(
        source=Path(path),
        fleet=fleet,
        robot_id=robot_id,
        params=params,
        base_cls=base_cls,  # type: ignore[arg-type]
        base_kwargs=base_kwargs,
        light_cls=light_cls,  # type: ignore[arg-type]
        light_kwargs=light_kwargs,
        bus=bus,
        options=options,
        odom_origin=odom_origin,
        lux_per_unit=lux_per_unit,
        radius_m=radius_m,
        safety=safety_from_config(
            section(data, "safety", ""),
            "safety",
            real_base=data["base"].get("driver") != "loopback",
            radius_m=radius_m,
        ),
        truth=truth,
    )
    check_pairing(cfg)  # the drivers as the daemon builds them (constructors do no I/O)
    return cfg


def fleet_roster(raw: Mapping[str, Any]) -> tuple[str, ...]:
    """The robot ids of a fleet file (the default of ``bus.security.robots``); () for a robot."""
    robots = raw.get("robots")
    return tuple(str(r) for r in robots) if isinstance(robots, Mapping) else ()


def _check_full_scale(rob: Mapping[str, Any], lux_per_unit: float, params: CoverageParams) -> None:
    """The sensor's full scale in density units must fit under a_max: an honest reading above
    it would need an estimate the projection forbids."""
    if rob.get("light_full_scale_lux") is None:
        return
    full = number(rob, "light_full_scale_lux", "robot", lo=0.0, strict_lo=True)
    if full / lux_per_unit > params.a_max * (1 + 1e-12):
        raise ConfigError(
            "coverage.estimator.a_max",
            f"{params.a_max:g} is below the light's full scale: robot.light_full_scale_lux / "
            f"robot.lux_per_unit = {full / lux_per_unit:g} density units",
        )


def fleet_slot_ms(raw: Mapping[str, Any], robot: str | None, period_ms: float) -> float | None:
    """Robot k of a fleet file's n robots ticks k * period / n into the period; a robot file
    has no slot (its loop keeps the phase it started with)."""
    robots = raw.get("robots")
    if not isinstance(robots, Mapping) or robot not in robots:
        return None
    return list(robots).index(robot) * period_ms / len(robots)


def fleet_peers(raw: Mapping[str, Any], robot: str | None) -> list[str]:
    """The other robots a fleet file lists (a robot file lists none)."""
    robots = raw.get("robots")
    return [str(r) for r in robots if r != robot] if isinstance(robots, Mapping) else []


def _truth(
    data: Mapping[str, Any], light_cls: type, params: CoverageParams
) -> dict[str, Any] | None:
    """``truth:`` is required by a simulated light sensor and meaningless for a real one."""
    needs = "field" in getattr(light_cls, "INJECTED", ())
    truth = section(data, "truth", "")
    if needs and not truth:
        raise ConfigError("truth", "missing (the simulated light sensor reads this density)")
    if not needs and truth:
        raise ConfigError("truth", "only a simulated light sensor (loopback, field) reads a truth")
    if not truth:
        return None
    from adacov.runtime.truth import TrueDensity

    TrueDensity.from_config(truth, params.basis, "truth")
    return truth
