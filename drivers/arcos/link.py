"""The byte link to an ARCOS server: a pyserial URL, the packet parser and arrival stamps.

``serial_for_url`` gives one code path for ``/dev/ttyUSB0``, a pty, ``socket://host:8101`` and
``spy://``. Errors of the port become DriverUnavailable (opening) or DriverLinkLost (open link).
"""

from __future__ import annotations

import contextlib
import os
import select
import stat
import threading
import time
from collections.abc import Callable

import serial

from adacov.drivers.arcos.protocol import Packet, PacketParser
from adacov.drivers.base import DriverLinkLost, DriverUnavailable

#: docs/arcos.md §3.1/§3.3: give up a half-received packet after ~100 ms of silence (ARIA's value)
PARTIAL_TIMEOUT_S = 0.1


def is_pty(path: str) -> bool:
    """True for a pseudo-terminal slave (Linux Unix98 ptys have majors 136–143)."""
    try:
        st = os.stat(path)
    except OSError:
        return False
    real = os.path.realpath(path)
    return real.startswith("/dev/pts/") or (
        stat.S_ISCHR(st.st_mode) and 136 <= os.major(st.st_rdev) <= 143
    )


class Link:
    """One open connection. Thread safety: one reader thread calls ``read_packets``; writers may
    be any thread (``write`` holds a lock)."""

    def __init__(self, url: str, baudrate: int, clock: Callable[[], float]) -> None:
        self.url = url
        self.baudrate = baudrate
        self._clock = clock
        self._port: serial.SerialBase | None = None
        self._fd: int | None = None
        self._write_lock = threading.Lock()
        self.parser = PacketParser()
        self.is_serial = False  # a real serial line (not a socket, loop:// or a pty)
        self._last_rx_monotonic = 0.0
        self.bytes_in = 0
        self.bytes_out = 0

    def open(self) -> None:
        try:
            port = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=0)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DriverUnavailable(f"cannot open ARCOS port {self.url!r}: {exc}") from exc
        port.write_timeout = 1.0
        self._port = port
        self.is_serial = isinstance(port, serial.Serial) and not is_pty(str(port.port))
        try:
            self._fd = port.fileno()
        except (AttributeError, NotImplementedError, serial.SerialException):
            self._fd = None  # loop:// and friends: fall back to pyserial's timeout
        self._last_rx_monotonic = time.monotonic()

    @property
    def is_open(self) -> bool:
        return self._port is not None

    def set_baudrate(self, baudrate: int) -> None:
        if self._port is not None and self.is_serial:
            self._port.baudrate = baudrate
            self.baudrate = baudrate

    def reset_input(self) -> None:
        """Forget received bytes (after a baud change: what is buffered is at the old rate)."""
        reset = getattr(self._port, "reset_input_buffer", None)  # not on every URL handler
        if reset is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                reset()
        self.parser = PacketParser()

    def write(self, data: bytes) -> None:
        port = self._port
        if port is None:
            raise DriverLinkLost(f"ARCOS link {self.url!r} is not open")
        try:
            with self._write_lock:
                port.write(data)
        except (serial.SerialException, OSError) as exc:
            raise DriverLinkLost(f"ARCOS link {self.url!r} lost while writing: {exc}") from exc
        self.bytes_out += len(data)

    def read_packets(self, wait_s: float) -> list[tuple[float, Packet]]:
        """Wait up to ``wait_s`` for bytes; return the complete packets, each with its arrival
        stamp from the injected clock. Raises DriverLinkLost when the port fails or closes."""
        data = self._read(wait_s)
        now_monotonic = time.monotonic()
        if data:
            self._last_rx_monotonic = now_monotonic
            self.bytes_in += len(data)
            stamp = self._clock()
            return [(stamp, p) for p in self.parser.feed(data)]
        if self.parser.pending and now_monotonic - self._last_rx_monotonic > PARTIAL_TIMEOUT_S:
            stamp = self._clock()
            return [(stamp, p) for p in self.parser.drop_partial()]
        return []

    def _read(self, wait_s: float) -> bytes:
        port = self._port
        if port is None:
            raise DriverLinkLost(f"ARCOS link {self.url!r} is not open")
        try:
            if self._fd is not None:
                ready, _, _ = select.select([self._fd], [], [], wait_s)
                # timeout 0: read returns everything available now; an EOF raises SerialException
                return port.read(65536) if ready else b""
            port.timeout = wait_s
            return port.read(getattr(port, "in_waiting", 0) or 1)
        except (serial.SerialException, OSError, ValueError, TypeError) as exc:
            # ValueError/TypeError: the fd was closed under select by close() in another thread
            raise DriverLinkLost(f"ARCOS link {self.url!r} lost while reading: {exc}") from exc

    def drain(self, duration_s: float) -> int:
        """Read and discard packets for ``duration_s`` (docs/arcos.md §4.1 step 1); count them."""
        end = time.monotonic() + duration_s
        n = 0
        while (left := end - time.monotonic()) > 0:
            n += len(self.read_packets(min(left, 0.02)))
        return n

    def close(self) -> None:
        port, self._port, self._fd = self._port, None, None
        if port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                port.close()  # already gone: closing is best effort
