"""Stop signals (SIGTERM, SIGINT) handled on a thread of their own, never inside the handler.

A Python signal handler runs in the main thread between two bytecodes, and that can be inside
``threading.Event.wait`` or ``Condition.wait`` while the thread holds the condition's lock (the
bookkeeping just before a timed wait, and just after it). A handler that then calls ``set()``
on that event waits for a lock its own thread holds, forever. A daemon whose loop sleeps in
``Event.wait(timeout)`` ten times a second hung like this on SIGTERM now and then (its thread
dump: the handler inside ``Event.set``, under the loop's ``Event.wait``) until SIGKILL.

So the Python-level handler does nothing. ``signal.set_wakeup_fd`` has the interpreter's C-level
handler write each signal's number into a pipe, and a thread (``adacov-signals``) reading the
pipe makes the call, where taking any lock is safe.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Callable, Iterable
from types import FrameType
from typing import Any

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


def _nothing(signum: int, frame: FrameType | None) -> None:
    """The Python-level handler: the call happens on the watcher thread (see the module)."""


class StopSignals:
    """``on_signal(signum)`` on the watcher thread for each of ``signals`` received.

    ``install()`` must run on the main thread (Python's rule for handlers and the wakeup fd);
    ``uninstall()`` restores the previous handlers and wakeup fd. Usable as a context manager.
    """

    def __init__(
        self, on_signal: Callable[[int], Any], signals: Iterable[int] = STOP_SIGNALS
    ) -> None:
        self.on_signal = on_signal
        self.signals = tuple(int(s) for s in signals)
        self._previous: dict[int, Any] = {}
        self._old_fd = -1
        self._read_fd = self._write_fd = -1
        self._thread: threading.Thread | None = None

    def install(self) -> StopSignals:
        self._read_fd, self._write_fd = os.pipe()
        os.set_blocking(self._write_fd, False)  # set_wakeup_fd's requirement
        self._old_fd = signal.set_wakeup_fd(self._write_fd, warn_on_full_buffer=False)
        for s in self.signals:
            self._previous[s] = signal.signal(s, _nothing)
        self._thread = threading.Thread(target=self._watch, name="adacov-signals", daemon=True)
        self._thread.start()
        return self

    def _watch(self) -> None:
        while True:
            try:
                data = os.read(self._read_fd, 64)
            except OSError:  # closed by uninstall
                return
            if not data:
                return
            for signum in data:
                if signum in self.signals:
                    self.on_signal(signum)

    def uninstall(self) -> None:
        if self._thread is None:
            return
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        signal.set_wakeup_fd(self._old_fd)
        os.close(self._write_fd)  # the watcher reads end-of-file and returns
        self._thread.join(1.0)
        with contextlib.suppress(OSError):
            os.close(self._read_fd)
        self._thread = None
        self._previous.clear()

    def __enter__(self) -> StopSignals:
        return self.install()

    def __exit__(self, *exc: object) -> None:
        self.uninstall()
