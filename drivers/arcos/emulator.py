"""A fake Pioneer 3-AT speaking ARCOS, for bench tests without a robot (docs/arcos.md §11).

``ArcosEmulator`` is the pure state machine (emulator_core.py, commands in emulator_commands.py,
kinematics in emulator_motion.py); ``PtyServer`` and ``TcpServer`` run it in real time
(emulator_server.py). ``adacov arcos-emulator`` is the command-line front end.
"""

from __future__ import annotations

from adacov.drivers.arcos.emulator_core import (
    GOT_SYNC0,
    GOT_SYNC1,
    OPEN,
    SYNCED,
    WAIT_SYNC,
    ArcosEmulator,
)
from adacov.drivers.arcos.emulator_motion import TRACK_M, Motion, MotionLimits, ramp
from adacov.drivers.arcos.emulator_server import PtyServer, TcpServer

__all__ = [
    "GOT_SYNC0",
    "GOT_SYNC1",
    "OPEN",
    "SYNCED",
    "TRACK_M",
    "WAIT_SYNC",
    "ArcosEmulator",
    "Motion",
    "MotionLimits",
    "PtyServer",
    "TcpServer",
    "ramp",
]
