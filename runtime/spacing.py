"""Start poses that a real fleet can take: no two robots closer than twice the robot radius.

Used by the daemon's fleet files (``robot.odom_origin`` composed with a loopback base's
``start_pose``) and by the simulator's scenarios (``robots.poses``); an offender is a ConfigError
naming the key of the later of the two poses.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from adacov.runtime.config import ConfigError, join

#: a P3-AT's footprint is 0.63 x 0.51 m: its half-diagonal, the radius of a circle around it
P3AT_RADIUS_M = 0.41


def check_spacing(
    starts: Iterable[tuple[str, float, float]], radius_m: float, radius_key: str
) -> None:
    """``starts``: (key path, x_m, y_m) in the world frame; the first pair too close fails."""
    seen: list[tuple[str, float, float]] = []
    for key, x, y in starts:
        for other, ox, oy in seen:
            gap = math.hypot(x - ox, y - oy)
            if gap < 2.0 * radius_m:
                raise ConfigError(
                    key,
                    f"starts {gap:.2f} m from {other}: closer than twice {radius_key} "
                    f"({2.0 * radius_m:.2f} m), the robots would touch",
                )
        seen.append((key, x, y))


def fleet_starts(
    robots: Mapping[str, Any], select: Callable[[str], Mapping[str, Any]]
) -> list[tuple[str, float, float]]:
    """Each robot of a fleet file at its start: ``odom_origin`` composed with a ``start_pose``
    (the loopback base's, in the odometry frame). ``select(id)`` gives the merged mapping."""
    starts = []
    for rid in robots:
        try:
            data = select(str(rid))
        except ConfigError as exc:  # another robot's overrides: name them by their full path
            where = (
                exc.path if exc.path.startswith("robots") else join(join("robots", rid), exc.path)
            )
            raise ConfigError(where, exc.message) from exc
        ox, oy, opsi = _triple(_mapping(data.get("robot")).get("odom_origin"))
        sx, sy, _ = _triple(_mapping(data.get("base")).get("start_pose"))
        over = _mapping(robots[rid])
        key = (
            "base.start_pose" if "start_pose" in _mapping(over.get("base")) else "robot.odom_origin"
        )
        c, s = math.cos(opsi), math.sin(opsi)
        starts.append(
            (join(join("robots", str(rid)), key), ox + c * sx - s * sy, oy + s * sx + c * sy)
        )
    return starts


def _triple(value: Any) -> tuple[float, float, float]:
    # already validated where it matters (robot.odom_origin); a bad start_pose fails its driver
    try:
        x, y, psi = (float(v) for v in value)
    except (TypeError, ValueError, OverflowError):
        return 0.0, 0.0, 0.0
    if not all(math.isfinite(v) for v in (x, y, psi)):
        return 0.0, 0.0, 0.0
    return x, y, psi


def _mapping(value: Any) -> Mapping[str, Any]:
    """``value`` if it is a mapping, else empty (its own validation reports it)."""
    return value if isinstance(value, Mapping) else {}
