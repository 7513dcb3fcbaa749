"""``adacov demo --base emulator``: every daemon drives its own ``adacov arcos-emulator`` over TCP.

The loopback fleet file is rewritten for the ARCOS path: each robot's base is ``arcos`` on
``socket://127.0.0.1:<port>`` of an emulator started at the robot's start pose (``--pose``, the
robot's ``odom_origin``), in the lab's walls (``--room``), seeing the other emulators through a
shared directory (``--world``) with its sonar on; the light is the ``field`` driver. The safety
layer is on (a real base) unless ``safety`` says otherwise, and ``daemon.quorum`` is every other
robot.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path
from typing import Any

#: the emulator's top speeds (P3-AT: 0.7 m/s, 140 deg/s): the demo's limits under them
EMULATOR_V_MAX_M_S = 0.7
EMULATOR_OMEGA_MAX_RAD_S = 2.4


def emulator_cmd(port: int, name: str, pose: list[float], room: list[float], world: Path) -> list:
    from adacov.tools.demo.fleet import adacov_cmd

    return adacov_cmd(
        "arcos-emulator", "--tcp", f"127.0.0.1:{port}", "--name", name, "--sonar",
        "--pose", ",".join(f"{c:g}" for c in pose), "--room", ",".join(f"{c:g}" for c in room),
        "--world", str(world),
    )  # fmt: skip


def room_of(cfg: dict[str, Any]) -> list[float]:
    """The region's bounding box as X0,Y0,X1,Y1 (the lab's region is its room)."""
    xs = [p[0] for p in cfg["coverage"]["region"]]
    ys = [p[1] for p in cfg["coverage"]["region"]]
    return [min(xs), min(ys), max(xs), max(ys)]


def over_emulators(
    cfg: dict[str, Any], ports: list[int], safety: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The loopback fleet file ``cfg`` with arcos bases on ``ports`` and the field light."""
    out = copy.deepcopy(cfg)
    limits = out["coverage"]["limits"]
    limits["v_m_s"] = min(limits["v_m_s"], EMULATOR_V_MAX_M_S)
    limits["omega_rad_s"] = min(limits["omega_rad_s"], EMULATOR_OMEGA_MAX_RAD_S)
    out["base"] = {"driver": "arcos", "port": "socket://127.0.0.1:1"}
    out["light"] = {"driver": "field"}
    if safety is not None:
        out["safety"] = safety
    # bodies that can touch: no robot moves before it has heard every peer it could drive into
    # (a peer it has no state of is seen only by its sonar)
    out["daemon"] = {**out.get("daemon", {}), "quorum": len(out["robots"]) - 1}
    for (rid, over), port in zip(out["robots"].items(), ports, strict=True):
        pose = over.pop("base")["start_pose"]
        over["base"] = {"port": f"socket://127.0.0.1:{port}"}
        over["robot"] = {**over.get("robot", {}), "odom_origin": list(pose)}
        del rid
    return out


def start_emulators(
    procs: Any, cfg: dict[str, Any], ports: list[int], out: Path, stop: Any
) -> bool:
    """One emulator per robot of the loopback fleet ``cfg``; True once each printed its URL."""
    room, world = room_of(cfg), out / "world"
    names = []
    for (rid, over), port in zip(cfg["robots"].items(), ports, strict=True):
        name = f"emu-{rid}"
        procs.start(name, emulator_cmd(port, rid, over["base"]["start_pose"], room, world))
        names.append(name)
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline and not stop.is_set():
        if all("socket://" in procs.log_text(n) for n in names):
            return True
        if any(procs.procs[n].poll() is not None for n in names):
            return False
        time.sleep(0.05)
    return False
