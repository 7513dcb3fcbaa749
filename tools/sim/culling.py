"""Spatial culling for the in-process simulator: a robot's state reaches only the robots it can
matter to, so a robot's work per tick depends on its neighbours, not on the fleet size.

Robot i's Voronoi cell can be cut only by peers nearer than twice its farthest vertex R_i (the
clip's own stopping rule), so i is sent the states of the robots within

    r_i = CULL_FACTOR * 2 R_i + CULL_TICKS * u_max * dt

of it, judged at the positions of the last step (u_max: the fleet's fastest |u| then); a robot
that leaves that disc is sent one more state from outside it, so the position i keeps of it cannot
cut its cell either. ``misses`` counts ticks where a robot's new cell reached beyond the disc it
had been served (its cell may then have lacked a peer); the tests check it stays 0.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from adacov.runtime.local_bus import LocalBus, LocalHub

#: safety factors of the disc: on the cell radius, and ticks of motion at the fleet's top speed
CULL_FACTOR = 1.25
CULL_TICKS = 4.0
Array = npt.NDArray[Any]


class CulledHub(LocalHub):
    """A LocalHub whose robot-to-robot ``state`` puts go only to the robots in range."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._robot_of: dict[int, int] = {}  # id(bus) -> robot index
        self._allowed: list[set[int]] | None = None  # sender index -> receiving bus ids
        self._disc: list[set[int]] | None = None  # the same from this step's discs alone
        self._served: Array | None = None  # the disc radius each robot was served
        self._sending: LocalBus | None = None
        self._buses: list[LocalBus] = []
        self.misses = 0

    def track(self, bus: LocalBus) -> None:
        """Register robot ``len(tracked)``'s bus (in fleet order)."""
        self._robot_of[id(bus)] = len(self._buses)
        self._buses.append(bus)

    def update(self, positions: Array, cell_radii: Array, u_max: float, dt: float) -> None:
        """The discs for the next step, from this step's positions and cell radii."""
        from scipy.spatial import cKDTree

        P = np.asarray(positions, dtype=np.float64)
        R = np.asarray(cell_radii, dtype=np.float64)
        if self._served is not None:
            self.misses += int(np.count_nonzero(self._served < 2.0 * R))
        r = CULL_FACTOR * 2.0 * R + CULL_TICKS * u_max * dt
        r[~np.isfinite(r)] = math.inf
        tree = cKDTree(P)
        near = tree.query_ball_point(P, np.where(np.isfinite(r), r, 1e300))
        disc: list[set[int]] = [set() for _ in P]
        for i, senders in enumerate(near):  # robot i wants the states of robots in its disc
            for s in senders:
                disc[s].add(id(self._buses[i]))
        # one more state to the robots a sender just left (the discs of the last step only)
        before = self._disc if self._disc is not None else [set() for _ in P]
        self._allowed = [now | then for now, then in zip(disc, before, strict=True)]
        self._disc, self._served = disc, r
        self._routes = {}

    def _put(self, sender: LocalBus, key: str, payload: bytes, kind: Any) -> None:
        self._sending = sender if kind == "state" else None
        try:
            super()._put(sender, key, payload, kind)
        finally:
            self._sending = None

    def _targets(self, sender: LocalBus, key: str, liveliness: bool) -> list[Any]:
        targets = super()._targets(sender, key, liveliness)
        index = self._robot_of.get(id(sender))
        if liveliness or self._allowed is None or index is None or self._sending is not sender:
            return targets
        allowed = self._allowed[index]
        robots = self._robot_of
        return [t for t in targets if id(t.owner) in allowed or id(t.owner) not in robots]


def cell_radius(cell: Array, x: float, y: float) -> float:
    """The farthest vertex of a cell from (x, y); infinite for an empty cell."""
    c = np.asarray(cell, dtype=np.float64)
    if len(c) < 3:
        return math.inf
    return float(np.sqrt(np.max((c[:, 0] - x) ** 2 + (c[:, 1] - y) ** 2)))
