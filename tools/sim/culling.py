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
from collections.abc import Sequence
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
        self._allowed: list[list[int]] | None = None  # sender index -> receiving robot indices
        self._disc: list[set[int]] | None = None  # the same from this step's discs alone
        self._served: Array | None = None  # the disc radius each robot was served
        self._sending: LocalBus | None = None
        self._buses: list[LocalBus] = []
        # (sender, key) -> (per robot index its matching subscriptions, the untracked ones):
        # the hub's full route split once, so a culled put costs its disc, not the fleet
        self._split: dict[tuple[int, str], tuple[list[list[Any]], list[Any]]] = {}
        self.misses = 0

    def track(self, bus: LocalBus) -> None:
        """Register robot ``len(tracked)``'s bus (in fleet order)."""
        self._robot_of[id(bus)] = len(self._buses)
        self._buses.append(bus)
        self._split = {}

    def _subscriptions_changed(self) -> None:
        super()._subscriptions_changed()
        self._split = {}

    def _attach(self, bus: LocalBus) -> None:
        super()._attach(bus)
        self._split = {}

    def _detach(self, bus: LocalBus) -> None:
        super()._detach(bus)
        self._split = {}

    def update(
        self,
        positions: Array,
        cell_radii: Array,
        u_max: float,
        dt: float,
        receivers: Sequence[int] | None = None,
    ) -> None:
        """The discs for the next step, from this step's positions and cell radii.

        ``receivers`` (default: every robot) are the robots whose discs are built: the others
        receive nothing on this hub (a split process's ghosts of the other process's robots).
        """
        from scipy.spatial import cKDTree

        P = np.asarray(positions, dtype=np.float64)
        R = np.asarray(cell_radii, dtype=np.float64)
        recv = np.arange(len(P)) if receivers is None else np.asarray(receivers, dtype=np.intp)
        if self._served is not None:
            self.misses += int(np.count_nonzero(self._served[recv] < 2.0 * R[recv]))
        r = CULL_FACTOR * 2.0 * R + CULL_TICKS * u_max * dt
        r[~np.isfinite(r)] = math.inf
        tree = cKDTree(P)
        near = tree.query_ball_point(P[recv], np.where(np.isfinite(r), r, 1e300)[recv])
        disc: list[set[int]] = [set() for _ in P]
        for i, senders in zip(recv.tolist(), near, strict=True):  # i wants these robots' states
            for s in senders:
                disc[s].add(i)
        # one more state to the robots a sender just left (the discs of the last step only)
        before = self._disc if self._disc is not None else [set() for _ in P]
        self._allowed = [sorted(now | then) for now, then in zip(disc, before, strict=True)]
        self._disc, self._served = disc, r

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
        by_robot, others = self._split_route(sender, key, targets)
        return [t for i in self._allowed[index] for t in by_robot[i]] + others

    def _split_route(
        self, sender: LocalBus, key: str, targets: list[Any]
    ) -> tuple[list[list[Any]], list[Any]]:
        route = (id(sender), key)
        held = self._split.get(route)
        if held is None:
            by_robot: list[list[Any]] = [[] for _ in self._buses]
            others = []
            for t in targets:
                i = self._robot_of.get(id(t.owner))
                (others if i is None else by_robot[i]).append(t)
            held = self._split[route] = (by_robot, others)
        return held


def report_discs(reports: Sequence[Any]) -> tuple[Array, Array, float]:
    """(positions (n, 2), cell radii (n,), the fastest |u|) of robots' TickReports: what
    ``CulledHub.update`` takes for the next step."""
    P = np.array([r.pose[:2] for r in reports], dtype=np.float64).reshape(-1, 2)
    R = np.array([cell_radius(r.result.cell, *r.pose[:2]) for r in reports], dtype=np.float64)
    u_max = max((abs(r.result.steering.u) for r in reports), default=0.0)
    return P, R, u_max


def cell_radius(cell: Array, x: float, y: float) -> float:
    """The farthest vertex of a cell from (x, y); infinite for an empty cell."""
    c = np.asarray(cell, dtype=np.float64)
    if len(c) < 3:
        return math.inf
    return float(np.sqrt(np.max((c[:, 0] - x) ** 2 + (c[:, 1] - y) ** 2)))
