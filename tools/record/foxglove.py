"""Serve the fleet live to Foxglove/Lichtblick (``adacov record --foxglove``), optional extra.

``scene_entities`` is pure: latest states + region -> entity descriptions (region outline, Voronoi
cells, robots as heading arrows with labels, centroids). ``FoxgloveBridge`` turns them into
``SceneUpdate`` messages on ``/adacov/scene`` and per-robot JSON series on ``/adacov/<robot>``
over foxglove-sdk's WebSocket server. The SDK is imported only here, and only when asked for.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from adacov.runtime.messages import StateMsg
from adacov.runtime.validation import StateValidator
from adacov.tools.record.mcap_io import validate_unknown_m

INSTALL_HINT = "the Foxglove bridge needs foxglove-sdk: pip install 'adacov[foxglove]'"
Color = tuple[float, float, float, float]
MODE_COLORS: dict[str, Color] = {
    "running": (0.1, 0.7, 0.2, 1.0),
    "paused": (0.95, 0.75, 0.1, 1.0),
    "stopped": (0.5, 0.5, 0.5, 1.0),
    "estop": (0.9, 0.1, 0.1, 1.0),
    "fault": (0.9, 0.1, 0.1, 1.0),
}
LOST: Color = (0.3, 0.3, 0.3, 0.5)


def require_foxglove() -> Any:
    try:
        import foxglove
    except ImportError as exc:
        raise ImportError(INSTALL_HINT) from exc
    return foxglove


@dataclass(frozen=True)
class Entity:
    """One scene entity: ``line`` (closed polyline), ``arrow`` (pose + heading) or ``sphere``."""

    id: str
    kind: str
    points: tuple[tuple[float, float], ...] = ()
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)  # x, y, heading
    color: Color = (1.0, 1.0, 1.0, 1.0)
    text: str = ""
    metadata: dict[str, str] = field(default_factory=dict)


def _closed(vertices: Any) -> tuple[tuple[float, float], ...]:
    pts = tuple((float(x), float(y)) for x, y in vertices)
    return pts + pts[:1]


def scene_entities(
    states: Mapping[str, StateMsg], region: Any | None, lost: frozenset[str] = frozenset()
) -> list[Entity]:
    """The scene for the latest state of every robot; cells need the region (a ``Region``)."""
    out: list[Entity] = []
    if region is not None:
        out.append(Entity("region", "line", _closed(region.vertices), color=(0, 0, 0, 1)))
    live = {r: s for r, s in sorted(states.items()) if r not in lost}
    if region is not None and live:
        out += _cells(region, live)
    for robot, s in sorted(states.items()):
        color = LOST if robot in lost else MODE_COLORS.get(s.mode, (1, 1, 1, 1))
        label = f"{robot} {'lost' if robot in lost else s.mode} ρ={s.rho:.2f}"
        meta = {"mode": s.mode, "seq": str(s.seq)}
        out.append(
            Entity(f"robot/{robot}", "arrow", pose=s.pose, color=color, text=label, metadata=meta)
        )
        if robot not in lost:
            cx, cy = s.centroid
            out.append(Entity(f"centroid/{robot}", "sphere", pose=(cx, cy, 0.0), color=color))
    return out


def _cells(region: Any, live: Mapping[str, StateMsg]) -> list[Entity]:
    import numpy as np

    from adacov.runtime.coverage.geometry import voronoi_partition

    positions = np.array([s.pose[:2] for s in live.values()], dtype=float)
    if len(np.unique(positions.round(9), axis=0)) != len(positions):
        return []  # two robots on one spot: no partition to draw this time
    cells = voronoi_partition(region, positions)
    return [
        Entity(f"cell/{r}", "line", _closed(c), color=(0.2, 0.4, 1.0, 0.8))
        for r, c in zip(live, cells, strict=True)
    ]


def series(recv_time_s: float, s: StateMsg) -> dict[str, Any]:
    """The per-robot numbers worth a Plot panel (JSON channel ``/adacov/<robot>``)."""
    return {
        "recv_time": recv_time_s,
        "rho": s.rho,
        "alpha": s.alpha,
        "theta": s.theta,
        "u": s.velocity[0],
        "omega": s.velocity[1],
        "phi_meas": s.phi_meas,
        "battery_v": s.battery_v,
        "peers": s.peers,
        "mode": s.mode,
        **{f"loop_{k}": v for k, v in s.loop.items()},
    }


def heading_quaternion(psi_rad: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the rotation by ``psi_rad`` about the z axis (Foxglove's frame is ENU)."""
    return (0.0, 0.0, math.sin(psi_rad / 2), math.cos(psi_rad / 2))


def to_scene_update(entities: Sequence[Entity], stamp_s: float, frame: str = "map") -> Any:
    """foxglove ``SceneUpdate`` of the entities (the SDK must be installed)."""
    m = require_foxglove().messages
    sec = int(stamp_s)
    ts = m.Timestamp(sec=sec, nsec=int((stamp_s - sec) * 1e9))
    out = []
    for e in entities:
        col = m.Color(r=e.color[0], g=e.color[1], b=e.color[2], a=e.color[3])
        x, y, psi = e.pose
        pose = m.Pose(
            position=m.Vector3(x=x, y=y, z=0.0),
            orientation=m.Quaternion(**dict(zip("xyzw", heading_quaternion(psi), strict=True))),
        )
        kw: dict[str, Any] = {}
        if e.kind == "line":
            pts = [m.Point3(x=px, y=py, z=0.0) for px, py in e.points]
            kw["lines"] = [m.LinePrimitive(points=pts, thickness=0.03, color=col)]
        elif e.kind == "arrow":
            kw["arrows"] = [
                m.ArrowPrimitive(
                    pose=pose,
                    shaft_length=0.3,
                    shaft_diameter=0.06,
                    head_length=0.15,
                    head_diameter=0.15,
                    color=col,
                )
            ]
        elif e.kind == "sphere":
            kw["spheres"] = [
                m.SpherePrimitive(pose=pose, size=m.Vector3(x=0.1, y=0.1, z=0.1), color=col)
            ]
        if e.text:
            kw["texts"] = [
                m.TextPrimitive(
                    pose=pose,
                    billboard=True,
                    font_size=14.0,
                    scale_invariant=True,
                    color=col,
                    text=e.text,
                )
            ]
        meta = [m.KeyValuePair(key=k, value=v) for k, v in e.metadata.items()]
        out.append(m.SceneEntity(timestamp=ts, frame_id=frame, id=e.id, metadata=meta, **kw))
    return m.SceneUpdate(entities=out)


class FoxgloveBridge:
    """Latest state per robot -> the scene at most ``rate_hz`` times a second, series always."""

    def __init__(
        self,
        fleet: str,
        *,
        params: Any = None,
        host: str = "127.0.0.1",
        port: int = 8765,
        rate_hz: float = 5.0,
    ) -> None:
        self.fleet = fleet
        self.region = None if params is None else params.region
        self.host, self.port, self.period_s = host, port, 1.0 / rate_hz
        bounds = (-math.inf, -math.inf, math.inf, math.inf)
        m = None if params is None else params.basis.m
        self._m, self._bounds = m, bounds if params is None else params.region.bounds
        self._validator: StateValidator | None = None
        self._validators: dict[str, StateValidator] = {}  # without a config: m from the states
        self.latest: dict[str, StateMsg] = {}
        self._heard: dict[str, float] = {}
        self.stale_s = 2.0  # no state for this long: drawn as lost (grey), not removed
        self._server: Any = None
        self._scene: Any = None
        self._series: dict[str, Any] = {}
        self._last_scene = 0.0

    def open(self) -> None:
        fg = require_foxglove()
        from foxglove.channels import SceneUpdateChannel

        self._server = fg.start_server(name=f"adacov {self.fleet}", host=self.host, port=self.port)
        self._scene = SceneUpdateChannel("/adacov/scene")

    def on_state(self, recv_time_s: float, key: str, payload: bytes) -> None:
        if "/state/" not in key:
            return
        if self._validator is None and self._m is not None:
            self._validator = StateValidator(self.fleet, self._m, self._bounds)
        if self._validator is not None:
            msg = self._validator.validate(key, payload)
        else:
            msg = validate_unknown_m(self._validators, self.fleet, key, payload)
        if msg is None:
            return
        self.latest[msg.robot] = msg
        self._heard[msg.robot] = recv_time_s
        if msg.robot not in self._series:
            self._series[msg.robot] = require_foxglove().Channel(f"/adacov/{msg.robot}")
        self._series[msg.robot].log(series(recv_time_s, msg))
        now = time.monotonic()
        if self._scene is not None and now - self._last_scene >= self.period_s:
            self._last_scene = now
            lost = frozenset(r for r, t in self._heard.items() if recv_time_s - t > self.stale_s)
            update = to_scene_update(scene_entities(self.latest, self.region, lost), recv_time_s)
            self._scene.log(update)

    def close(self) -> None:
        if self._server is not None:
            self._server.stop()
            self._server = None
