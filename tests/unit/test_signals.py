"""Stop signals handled on their own thread (runtime/signals.py), never inside the handler."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading

from adacov.runtime.signals import StopSignals


def test_the_call_runs_on_the_watcher_thread_with_the_signal_number() -> None:
    seen: list[tuple[int, str]] = []
    called = threading.Event()

    def on_signal(signum: int) -> None:
        seen.append((signum, threading.current_thread().name))
        called.set()

    before = signal.getsignal(signal.SIGUSR2)
    with StopSignals(on_signal, (signal.SIGUSR2,)):
        os.kill(os.getpid(), signal.SIGUSR2)
        assert called.wait(10.0)
    assert seen == [(signal.SIGUSR2, "adacov-signals")]
    assert signal.getsignal(signal.SIGUSR2) is before  # restored
    assert signal.set_wakeup_fd(-1) == -1  # and the wakeup fd given back (none before)


def test_other_signals_do_not_call() -> None:
    calls: list[int] = []
    got_usr1 = threading.Event()
    old = signal.signal(signal.SIGUSR1, lambda *_: got_usr1.set())
    try:
        with StopSignals(calls.append, (signal.SIGUSR2,)) as watch:
            os.kill(os.getpid(), signal.SIGUSR1)  # written to the pipe too, and skipped
            assert got_usr1.wait(10.0)
            os.kill(os.getpid(), signal.SIGUSR2)
            assert watch._thread is not None
        assert calls == [signal.SIGUSR2]
    finally:
        signal.signal(signal.SIGUSR1, old)


#: the main thread sleeps in Event.wait(timeout) over and over, as the daemon's loop does,
#: while another process signals it thousands of times; each call sets that very event
_STORM = """
import os, sys, threading, time
sys.path[:0] = [{path!r}]
from adacov.runtime.signals import StopSignals
import signal
ev, count = threading.Event(), [0]
def on_signal(signum):
    count[0] += 1
    ev.set()
StopSignals(on_signal, (signal.SIGUSR2,)).install()
print(os.getpid(), flush=True)
while count[0] < {n}:
    ev.wait(0.0001)
    ev.clear()
signal.signal(signal.SIGUSR2, signal.SIG_IGN)  # the parent may still be sending
print("done", count[0], flush=True)
"""


def test_a_signal_storm_on_an_event_the_main_thread_waits_on_never_deadlocks() -> None:
    """With the call in the handler, set() waits for the condition lock that the interrupted
    wait of the same thread holds (the daemon that hung on SIGTERM); here it must not."""
    n = 3000
    proc = subprocess.Popen(
        [sys.executable, "-c", _STORM.format(path="", n=n)],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    pid = int(proc.stdout.readline())
    last: list[str] = []
    reader = threading.Thread(target=lambda: last.append(proc.stdout.read()))  # type: ignore[union-attr]
    reader.start()
    sent = 0
    while reader.is_alive() and sent < 200 * n:  # signals coalesce: send until it is done
        os.kill(pid, signal.SIGUSR2)
        sent += 1
    reader.join(60)
    proc.wait(60)
    out = last[0] if last else ""
    assert proc.returncode == 0 and out.startswith("done"), out


#: a signal that arrives while the main thread holds the event's lock, as Event.wait does just
#: before and after its timed wait: the call must still set the event once the lock is free
_IN_THE_WINDOW = """
import os, signal, sys, threading, time
{setup}
with ev._cond:  # the lock Event.wait holds around its timed wait (CPython's Event)
    os.kill(os.getpid(), signal.SIGUSR2)
    time.sleep(0.05)  # the Python-level handler runs here, on this thread, inside the lock
print("set" if ev.wait(10) else "not set", flush=True)
"""
_OLD = "ev = threading.Event()\nsignal.signal(signal.SIGUSR2, lambda *_: ev.set())"
_NEW = (
    "from adacov.runtime.signals import StopSignals\nev = threading.Event()\n"
    "StopSignals(lambda s: ev.set(), (signal.SIGUSR2,)).install()"
)


def _in_the_window(setup: str, hang_s: float) -> str | None:
    """The child's output, or None if it hung (killed after ``hang_s``)."""
    code = _IN_THE_WINDOW.format(setup=setup)
    try:
        done = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=hang_s
        )
    except subprocess.TimeoutExpired:
        return None
    return done.stdout.strip()


def test_a_signal_inside_the_events_lock_sets_the_event() -> None:
    assert _in_the_window(_NEW, 60.0) == "set"
    # the handler pattern it replaces hangs here for good (the daemon's SIGTERM hang, made
    # deterministic), so a few seconds tell
    assert _in_the_window(_OLD, 3.0) is None
