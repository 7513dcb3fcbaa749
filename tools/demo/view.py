"""The demo's live view: the fleet table of ``adacov monitor`` (``tools/ops/table.py``) under a
heading with the demo's clock and light, refreshed from the observer, or plain text every 5 s."""

from __future__ import annotations

import threading
import time
from typing import Any

from adacov.tools.ops import table
from adacov.tools.ops.view import FleetSnapshot


class DemoView:
    """Runs until the duration is over, ``stop`` is set (Ctrl-C) or every daemon has exited."""

    def __init__(
        self,
        obs: Any,
        ids: list[str],
        t_epoch: float,
        duration_s: float,
        switch_at_s: float,
        procs: Any,
    ) -> None:
        self.obs, self.ids, self.t_epoch = obs, ids, t_epoch
        self.duration_s, self.switch_at_s, self.procs = duration_s, switch_at_s, procs
        obs.view.expect(ids)

    def elapsed(self) -> float:
        return time.monotonic() - self.t_epoch

    def finished(self, stop: threading.Event) -> bool:
        if stop.is_set() or self.elapsed() >= self.duration_s:
            return True
        return all(self.procs.procs[r].poll() is not None for r in self.ids)

    def run(self, stop: threading.Event, *, tui: bool) -> None:
        if not tui:
            self._plain(stop)
            return
        from rich.live import Live

        with Live(self.table(), refresh_per_second=4, transient=False) as live:
            while not self.finished(stop):
                stop.wait(0.25)
                live.update(self.table())
        print()

    def _plain(self, stop: threading.Event) -> None:
        next_print = 0.0
        while not self.finished(stop):
            if self.elapsed() >= next_print:
                print(self.text(), flush=True)
                next_print += 5.0
            stop.wait(0.25)
        print(self.text(), flush=True)

    def heading(self, snap: FleetSnapshot) -> str:
        t = self.elapsed()
        light = "source 1 (1.2, 1.6)" if t < self.switch_at_s else "source 2 (3.5, 5.0)"
        return (
            f"t = {t:5.1f} / {self.duration_s:g} s   light: {light} (switch at "
            f"{self.switch_at_s:g} s)   online {snap.alive}/{len(self.ids)}"
        )

    def text(self) -> str:
        snap = self.obs.view.snapshot()
        return table.lines(snap, self.heading(snap))

    def table(self) -> Any:
        snap = self.obs.view.snapshot()
        return table.render(snap, self.heading(snap))
