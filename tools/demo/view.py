"""The demo's live view: a rich table of the fleet (robot, mode, pose, ρ, neighbours, loop rate)
refreshed from the observer's newest states, or a plain line every 5 s without a terminal UI."""

from __future__ import annotations

import math
import threading
import time
from typing import Any

from adacov.runtime.messages import StateMsg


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
                print(self.line(), flush=True)
                next_print += 5.0
            stop.wait(0.25)
        print(self.line(), flush=True)

    def rows(self) -> list[tuple[str, tuple[float, StateMsg] | None]]:
        snap = self.obs.snapshot()
        return [(r, snap.get(r)) for r in self.ids]

    def rho_bar(self) -> float:
        rhos = [m.rho for _, (t, m) in self._fresh()]
        return sum(rhos) / len(rhos) if rhos else math.nan

    def _fresh(self) -> list[tuple[str, tuple[float, StateMsg]]]:
        now = time.monotonic()
        return [(r, e) for r, e in self.rows() if e is not None and now - e[0] < 1.0]

    def header(self) -> str:
        t = self.elapsed()
        light = "source 1 (1.2, 1.6)" if t < self.switch_at_s else "source 2 (3.5, 5.0)"
        return (
            f"t = {t:5.1f} / {self.duration_s:g} s   light: {light} (switch at "
            f"{self.switch_at_s:g} s)   ρ̄ = {self.rho_bar():.3f} m   "
            f"online {len(self._fresh())}/{len(self.ids)}"
        )

    def line(self) -> str:
        parts = [self.header()]
        for r, entry in self.rows():
            if entry is None:
                parts.append(f"  {r}: no state yet")
                continue
            m = entry[1]
            parts.append(
                f"  {r}: {m.mode:8s} ({m.pose[0]:.2f}, {m.pose[1]:.2f}) ρ {m.rho:.3f} "
                f"nbrs {','.join(m.neighbours) or '-'} {m.loop.get('rate_hz', 0.0):.1f} Hz"
            )
        return "\n".join(parts)

    def table(self) -> Any:
        from rich.table import Table

        table = Table(title=self.header(), title_justify="left")
        for col in ("robot", "mode", "x [m]", "y [m]", "ψ [rad]", "ρ [m]", "neighbours"):
            table.add_column(col, justify="right" if "[" in col else "left", no_wrap=True)
        table.add_column("peers", justify="right")
        table.add_column("loop [Hz]", justify="right")
        table.add_column("age [s]", justify="right")
        now = time.monotonic()
        for r, entry in self.rows():
            if entry is None:
                table.add_row(r, "[dim]starting[/dim]", *[""] * 8)
                continue
            t, m = entry
            age = now - t
            mode = m.mode if age < 1.0 else f"[red]lost ({m.mode})[/red]"
            table.add_row(
                r,
                mode,
                f"{m.pose[0]:.2f}",
                f"{m.pose[1]:.2f}",
                f"{m.pose[2]:+.2f}",
                f"{m.rho:.3f}",
                ",".join(m.neighbours) or "-",
                str(m.peers),
                f"{m.loop.get('rate_hz', 0.0):.1f}",
                f"{age:.1f}",
            )
        return table
