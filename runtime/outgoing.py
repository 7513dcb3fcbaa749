"""What a robot's state message says about one tick (docs/protocol.md): the fields the coverage
result and the odometry give, and the rejections counted on the bus before any decoding.

``Robot`` adds its identity, mode and supervision around them.
"""

from __future__ import annotations

import math
from typing import Any

from adacov.drivers.base import Odometry
from adacov.runtime.bus import LatestSubscription
from adacov.runtime.coverage.tick import TickResult


def tick_fields(
    result: TickResult,
    pose: tuple[float, float, float],
    command: tuple[float, float],
    phi: float | None,
    odo: Odometry,
) -> dict[str, Any]:
    """The state fields of one tick; the centroid is the pose when the cell has no mass."""
    st = result.steering
    centroid = result.integrals.centroid if result.integrals.mass > 0 else pose[:2]
    return {
        "pose": pose,
        "velocity": command,
        "a_hat": tuple(result.state.a_hat.tolist()),
        "centroid": (float(centroid[0]), float(centroid[1])),
        "rho": st.rho,
        "alpha": st.alpha,
        "theta": st.theta,
        "neighbours": tuple(result.neighbours),
        "battery_v": odo.battery_v if math.isfinite(odo.battery_v) else None,
        "phi_meas": phi,
        "stall": odo.stall,
        "bumpers": odo.bumpers,
    }


def with_bus_drops(rejected: dict[str, int], latest: LatestSubscription | None) -> dict[str, int]:
    """``rejected`` plus what a deferred subscription dropped on the bus before decoding:
    oversized payloads ("size") and samples on keys beyond its spare slots ("overflow")."""
    if latest is None:
        return rejected
    slots = latest.slots
    for reason, count in (("size", slots.oversize), ("overflow", slots.overflowed)):
        if count:
            rejected[reason] = rejected.get(reason, 0) + count
    return rejected
