"""What the ``arcos`` driver knows about its robot beyond odometry (for ``adacov probe``, tests).

``ArcosState`` owns what the reader thread writes (session, link, newest SIP and odometry, sonar)
and the lock that guards it; ``ArcosBase`` holds one as ``status``: composition, not a mixin.
"""

from __future__ import annotations

import math
import threading

from adacov.drivers.arcos.handshake import Session
from adacov.drivers.arcos.link import Link
from adacov.drivers.arcos.protocol import ArcosConfig, Sip
from adacov.drivers.base import Odometry


class ArcosState:
    """Identity, CONFIG, battery, motor flag, stall, bumpers, sonar and link counters."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.session: Session | None = None
        self.link: Link | None = None
        self.latest: Odometry | None = None
        self.last_sip: Sip | None = None
        self.sonar: dict[int, float] = {}

    @property
    def identity(self) -> tuple[str, str, str]:
        s = self.session
        return ("", "", "") if s is None else (s.name, s.robot_class, s.subclass)

    @property
    def config(self) -> ArcosConfig | None:
        return None if self.session is None else self.session.config

    @property
    def battery_v(self) -> float:
        odo = self.latest
        return math.nan if odo is None else odo.battery_v

    @property
    def motors_enabled(self) -> bool:
        odo = self.latest
        return odo is not None and odo.motors_enabled

    @property
    def stall(self) -> bool:
        odo = self.latest
        return odo is not None and odo.stall

    @property
    def bumpers(self) -> tuple[int, int]:
        """(front, rear) bump-switch bit masks."""
        sip = self.last_sip
        return (0, 0) if sip is None else (sip.front_bumpers, sip.rear_bumpers)

    @property
    def link_stats(self) -> dict[str, int]:
        """The current link's counters: bytes, packets, skipped bytes and bad packets."""
        link = self.link
        if link is None:
            return {}
        p = link.parser
        return {"bytes_in": link.bytes_in, "bytes_out": link.bytes_out, "packets": p.packets,
                "skipped_bytes": p.skipped_bytes, "bad_packets": p.bad_packets}  # fmt: skip

    @property
    def sonar_mm(self) -> dict[int, float]:
        """Latest range per transducer (only the sonar new in each SIP are updated)."""
        with self.lock:
            return dict(self.sonar)
