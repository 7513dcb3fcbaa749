"""The relay's switch, pure: which frame goes where, when, or not at all (loss, delay, jitter,
partitions). No I/O and no clock of its own, so the unit tests drive it with a fake clock.

A learning Ethernet switch: a frame to a known MAC goes to that port, any other (broadcast, ARP,
unknown) to every other port. Each path (source port -> destination port) has its own impairment;
a path never reorders (a jittered frame leaves no earlier than the one before it on that path, as
on a radio link), which netem does only with ``rate``/``slot``.
"""

from __future__ import annotations

import heapq
import random
from collections import Counter
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Impairment:
    """One direction of one link: independent loss, then a delay of ``delay_ms`` ± ``jitter_ms``."""

    loss: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss <= 1.0:
            raise ValueError(f"loss must be in [0, 1], got {self.loss}")
        if self.delay_ms < 0 or self.jitter_ms < 0 or self.jitter_ms > self.delay_ms:
            raise ValueError("delay_ms >= jitter_ms >= 0 (a frame cannot leave before it came)")

    def describe(self) -> str:
        return f"loss {self.loss:.0%}, delay {self.delay_ms:g} ± {self.jitter_ms:g} ms"


CLEAN = Impairment()


@dataclass(order=True)
class _Queued:
    release: float
    seq: int
    dst: str = field(compare=False)
    frame: bytes = field(compare=False)


class Switch:
    """Ports by name; ``receive`` takes a frame, ``due`` hands out what may leave now."""

    def __init__(self, ports: list[str], rng: random.Random | None = None) -> None:
        self.ports = list(ports)
        self.rng = rng or random.Random()
        self.macs: dict[bytes, str] = {}
        self.default = CLEAN
        self.paths: dict[tuple[str, str], Impairment] = {}
        self.groups: list[set[str]] | None = None  # None: every port reaches every other
        self.counts: Counter[str] = Counter()
        self._queue: list[_Queued] = []
        self._last: dict[tuple[str, str], float] = {}
        self._seq = 0

    def impair(self, imp: Impairment, src: str | None = None, dst: str | None = None) -> None:
        """Set the impairment of every path from ``src`` (all if None) to ``dst`` (all if None)."""
        for name in (src, dst):
            if name is not None and name not in self.ports:
                raise ValueError(f"no port {name!r} (ports: {', '.join(self.ports)})")
        if src is None and dst is None:
            self.default, self.paths = imp, {}
            return
        for s in [src] if src else self.ports:
            for d in [dst] if dst else self.ports:
                if s != d:
                    self.paths[(s, d)] = imp

    def partition(self, groups: list[list[str]]) -> None:
        """Only ports within one group reach each other; ports in no group reach no one."""
        for name in (p for g in groups for p in g):
            if name not in self.ports:
                raise ValueError(f"no port {name!r} (ports: {', '.join(self.ports)})")
        self.groups = [set(g) for g in groups]

    def heal(self) -> None:
        self.groups = None

    def path(self, src: str, dst: str) -> Impairment:
        return self.paths.get((src, dst), self.default)

    def reachable(self, src: str, dst: str) -> bool:
        return self.groups is None or any(src in g and dst in g for g in self.groups)

    def receive(self, src: str, frame: bytes, now: float) -> None:
        """Queue ``frame`` from port ``src`` for each destination it survives to."""
        if len(frame) < 14:
            self.counts["runt"] += 1
            return
        dst_mac, src_mac = frame[0:6], frame[6:12]
        if not src_mac[0] & 1:  # a unicast source address: learn where it lives
            self.macs[src_mac] = src
        known = self.macs.get(dst_mac)
        targets = [known] if known and known != src else [p for p in self.ports if p != src]
        for dst in targets:
            self._forward(src, dst, frame, now)

    def _forward(self, src: str, dst: str, frame: bytes, now: float) -> None:
        if not self.reachable(src, dst):
            self.counts["partitioned"] += 1
            return
        imp = self.path(src, dst)
        if imp.loss and self.rng.random() < imp.loss:
            self.counts["lost"] += 1
            return
        delay = imp.delay_ms + (
            self.rng.uniform(-imp.jitter_ms, imp.jitter_ms) if imp.jitter_ms else 0
        )
        release = max(now + delay / 1000.0, self._last.get((src, dst), 0.0))
        self._last[(src, dst)] = release
        self._seq += 1
        heapq.heappush(self._queue, _Queued(release, self._seq, dst, frame))

    def due(self, now: float) -> list[tuple[str, bytes]]:
        """Frames whose time has come, in release order, as (destination port, frame)."""
        out = []
        while self._queue and self._queue[0].release <= now:
            q = heapq.heappop(self._queue)
            out.append((q.dst, q.frame))
        self.counts["forwarded"] += len(out)
        return out

    def next_release(self) -> float | None:
        return self._queue[0].release if self._queue else None

    def status(self) -> dict[str, object]:
        paths = {f"{s}->{d}": i.describe() for (s, d), i in sorted(self.paths.items())}
        groups = None if self.groups is None else [sorted(g) for g in self.groups]
        return {
            "ports": self.ports,
            "default": self.default.describe(),
            "paths": paths,
            "partition": groups,
            "queued": len(self._queue),
            "counts": dict(self.counts),
        }
