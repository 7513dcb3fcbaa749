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
        # the first step (``begin``): each tracked robot's place in the tick order (None: it
        # does not tick here), and the puts to robots that ticked before their sender, held back
        # until ``update`` knows the first step's cells
        self._rank: list[float] | None = None
        self._held_back: list[tuple[int, str, Any, list[tuple[int, Any]]]] = []
        self._holding: tuple[int, list[tuple[int, Any]]] | None = None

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

    def begin(self, positions: Array, order: Sequence[int], region: Any) -> None:
        """The first step's discs, before any robot has a cell: robot i, ticking after the
        robots before it in ``order``, sees only their states this step, so it is sent those
        within CULL_FACTOR times the reach of its cell among them (its first cell, exactly);
        the states of the robots after it are used on the next step, and are held back until
        ``update`` has that step's discs. Robots not in ``order`` (a split process's ghosts)
        tick elsewhere: their states are all held back. Only on a hub without latency or loss
        (there every put is delivered at once)."""
        from adacov.runtime.coverage.geometry import voronoi_cell_xy

        if self.latency_s > 0 or self.loss:
            return
        P = np.asarray(positions, dtype=np.float64)
        disc: list[set[int]] = [set() for _ in P]
        served = np.zeros(len(P))
        for t, i in enumerate(order):
            before = np.asarray(order[:t], dtype=np.intp)
            x, y = float(P[i, 0]), float(P[i, 1])
            cell, _ = voronoi_cell_xy(region, x, y, [str(j) for j in before], P[before])
            served[i] = CULL_FACTOR * 2.0 * cell_radius(cell, x, y)
            near = before[np.hypot(*(P[before] - P[i]).T) <= served[i]]
            for j in near.tolist():
                disc[j].add(i)
        rank = [math.inf] * len(P)
        for t, i in enumerate(order):
            rank[i] = t
        self._rank, self._disc, self._served = rank, disc, served
        self._allowed = [sorted(d) for d in disc]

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
        if self._rank is not None:
            self._release()

    def _release(self) -> None:
        """The first step's held-back puts, to the robots of the new discs, in put order (the
        clock has not moved: they are received when they would have been)."""
        held, self._held_back, self._rank = self._held_back, [], None
        assert self._allowed is not None
        for index, key, payload, waiting in held:
            allowed = set(self._allowed[index])
            for i, target in waiting:
                if i in allowed and target.active:
                    self.sent += 1
                    target.callback(key, payload)

    def _put(self, sender: LocalBus, key: str, payload: bytes, kind: Any) -> None:
        self._sending = sender if kind == "state" else None
        try:
            super()._put(sender, key, payload, kind)
            if self._holding is not None:
                index, waiting = self._holding
                self._held_back.append((index, key, payload, waiting))
        finally:
            self._sending, self._holding = None, None

    def _targets(self, sender: LocalBus, key: str, liveliness: bool) -> list[Any]:
        targets = super()._targets(sender, key, liveliness)
        index = self._robot_of.get(id(sender))
        if liveliness or self._allowed is None or index is None or self._sending is not sender:
            return targets
        by_robot, others = self._split_route(sender, key, targets)
        if self._rank is not None:  # the first step: later robots now, earlier ones held back
            rank, mine = self._rank, self._rank[index]
            later = [t for i in self._allowed[index] if rank[i] > mine for t in by_robot[i]]
            waiting = [(i, t) for i, ts in enumerate(by_robot) if rank[i] < mine for t in ts]
            self._holding = (index, waiting)
            return later + others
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
