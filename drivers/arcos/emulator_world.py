"""What an emulated P3-AT bumps into and its sonar sees: the room's walls and other robots.

``World`` is pure (world frame, metres): the room as a shapely polygon, the robot as a disc, the
other robots as discs at the positions last handed in. ``SharedPoses`` is the one piece of I/O:
emulators started with the same directory publish their world positions there (one small JSON
file each, replaced atomically) and read each other's, so separate processes see each other.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path

from shapely import LineString, Point, Polygon

#: sonar geometry of a P3-AT (docs/arcos.md §9): x mm forward, y mm left, heading deg
SONAR_POSES = (
    (147, 136, 90), (193, 119, 50), (227, 79, 30), (245, 27, 10), (245, -27, -10),
    (227, -79, -30), (193, -119, -50), (147, -136, -90), (-144, -136, -90), (-189, -119, -130),
    (-223, -79, -150), (-241, -27, -170), (-241, 27, 170), (-223, 79, 150), (-189, 119, 130),
    (-144, 136, 90),
)  # fmt: skip
MAX_RANGE_M = 5.0  # beyond this a sonar reports no echo (5000 mm, docs/arcos.md §6)
#: a sonar's beam is a cone: rays at these offsets (rad) from its axis, the nearest echo wins
BEAM_RAYS_RAD = (-0.2, -0.1, 0.0, 0.1, 0.2)
BODY_RADIUS_M = 0.3  # the emulated robot's disc: between a P3-AT's half width and half-diagonal


class World:
    """The room (a polygon, or None: an open floor) and other robots' discs, world frame."""

    def __init__(
        self, room: Sequence[tuple[float, float]] | None = None, radius_m: float = BODY_RADIUS_M
    ) -> None:
        self.room = Polygon(room) if room is not None else None
        if self.room is not None and not (self.room.is_valid and self.room.area > 0):
            raise ValueError("the room must be a simple polygon with a positive area")
        self.radius_m = float(radius_m)
        self.others: list[tuple[float, float]] = []  # other robots' centres

    def clearance(self, x: float, y: float) -> float:
        """Free distance around a robot centred at (x, y): negative when its disc overlaps a wall
        (or it is outside the room) or another robot."""
        gaps = [math.hypot(x - ox, y - oy) - 2.0 * self.radius_m for ox, oy in self.others]
        if self.room is not None:
            p = Point(x, y)
            wall = self.room.exterior.distance(p)
            gaps.append((wall if self.room.contains(p) else -wall) - self.radius_m)
        return min(gaps, default=math.inf)

    def blocked(self, old: tuple[float, float], new: tuple[float, float]) -> bool:
        """A step that would push the disc into a wall or a robot (or deeper in) is refused."""
        after = self.clearance(*new)
        return after < 0.0 and after < self.clearance(*old)

    def sonar_mm(self, pose: tuple[float, float, float]) -> tuple[tuple[int, int], ...]:
        """Range of each of the 16 transducers (mm, 5000 when nothing is in reach)."""
        x, y, psi = pose
        c, s = math.cos(psi), math.sin(psi)
        out = []
        for i, (sx, sy, sdeg) in enumerate(SONAR_POSES):
            ox, oy = x + (c * sx - s * sy) / 1000.0, y + (s * sx + c * sy) / 1000.0
            axis = psi + math.radians(sdeg)
            r = min(self._ray(ox, oy, axis + d) for d in BEAM_RAYS_RAD)
            out.append((i, round(1000.0 * min(r, MAX_RANGE_M))))
        return tuple(out)

    def _ray(self, ox: float, oy: float, angle: float) -> float:
        dx, dy = math.cos(angle), math.sin(angle)
        best = MAX_RANGE_M
        for px, py in self.others:  # ray against a disc: |o + t d - p| = r, smallest t >= 0
            fx, fy = ox - px, oy - py
            b = fx * dx + fy * dy
            disc = b * b - (fx * fx + fy * fy - self.radius_m**2)
            if disc >= 0.0:
                t = -b - math.sqrt(disc)
                if t >= 0.0:
                    best = min(best, t)
        if self.room is not None:
            ray = LineString([(ox, oy), (ox + dx * MAX_RANGE_M, oy + dy * MAX_RANGE_M)])
            hit = ray.intersection(self.room.exterior)
            if not hit.is_empty:
                best = min(best, Point(ox, oy).distance(hit))
        return best


class SharedPoses:
    """Emulators sharing ``directory`` see each other: each writes ``<name>.json`` with its world
    position and reads the others' (files not updated for ``stale_after_s`` are ignored)."""

    def __init__(self, directory: str | Path, name: str, *, period_s: float = 0.1,
                 stale_after_s: float = 2.0) -> None:  # fmt: skip
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.name, self.period_s, self.stale_after_s = name, period_s, stale_after_s
        self._path = self.directory / f"{name}.json"
        self._next = 0.0

    def sync(self, world: World, pose: tuple[float, float, float]) -> None:
        """At most every ``period_s``: publish ``pose`` and load the others into ``world``."""
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + self.period_s
        tmp = self._path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"x": pose[0], "y": pose[1]}))
        os.replace(tmp, self._path)  # readers never see half a file
        world.others = self._others(time.time())

    def _others(self, wall_now: float) -> list[tuple[float, float]]:
        found = []
        for path in self.directory.glob("*.json"):
            if path == self._path:
                continue
            try:
                if wall_now - path.stat().st_mtime > self.stale_after_s:
                    continue
                data = json.loads(path.read_text())
                found.append((float(data["x"]), float(data["y"])))
            except (OSError, ValueError, KeyError, TypeError):
                continue  # a robot that just left, or a file being replaced
        return found

    def close(self) -> None:
        self._path.unlink(missing_ok=True)
