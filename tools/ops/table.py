"""The fleet table: one renderer of a ``FleetSnapshot`` for ``adacov monitor`` and ``adacov demo``.

``render`` gives a rich Table (robots, then the fleet line ρ̄, c_a, H as its caption); ``lines``
gives the same content as plain text for a log or a terminal without a UI.
"""

from __future__ import annotations

import math
from typing import Any

from adacov.tools.ops.view import FleetSnapshot, RobotRow


def _num(value: float | None, fmt: str) -> str:
    return "-" if value is None or not math.isfinite(value) else format(value, fmt)


_STATUS_STYLE = {
    "ok": "green",
    "stale": "yellow",
    "lost": "bold red",
    "joining": "cyan",
    "missing": "bold red",
}
_MODE_STYLE = {"running": "green", "paused": "yellow", "estop": "bold red", "fault": "bold red"}


def title(snap: FleetSnapshot) -> str:
    return f"adacov fleet '{snap.fleet}' — {snap.alive} ok / {len(snap.robots)} seen"


def render(snap: FleetSnapshot, heading: str | None = None) -> Any:
    """A rich Table of a FleetSnapshot (robots, then the fleet line as the caption)."""
    from rich.table import Table

    table = Table(title=heading or title(snap), title_justify="left")
    for col in ("robot", "status", "mode", "x m", "y m", "ψ rad", "ρ m", "α rad", "neighbours"):
        table.add_column(col)
    for col in ("rate Hz", "p99 ms", "age s", "battery V", "rejected"):
        table.add_column(col, justify="right")
    table.add_column("safety")
    table.add_column("holds")
    table.add_column("suspects")
    for r in snap.robots:
        pose = r.pose or (None, None, None)
        rej = sum(r.rejected.values())
        reasons = ", ".join(f"{k}:{v}" for k, v in r.rejected.items())
        table.add_row(
            r.robot,
            f"[{_STATUS_STYLE.get(r.status, 'white')}]{r.status}[/]",
            f"[{_MODE_STYLE.get(r.mode or '', 'white')}]{r.mode or '-'}[/]",
            _num(pose[0], ".2f"),
            _num(pose[1], ".2f"),
            _num(pose[2], "+.2f"),
            _num(r.rho, ".3f"),
            _num(r.alpha, "+.2f"),
            ",".join(r.neighbours) or "-",
            _num(r.rate_hz, ".1f"),
            _num(r.period_p99_ms, ".1f"),
            _num(r.age_s, ".2f"),
            _num(r.battery_v, ".1f"),
            f"{rej} ({reasons})" if rej else "0",
            safety_text(r, rich=True),
            holds_text(r, rich=True),
            f"[yellow]{','.join(r.suspects)}[/]" if r.suspects else "-",
        )
    table.caption = fleet_line(snap)
    return table


def safety_text(r: RobotRow, *, rich: bool = False) -> str:
    """What the safety layer does now (STALL / BUMPER from the base first) and its counts."""
    now = "STALL" if r.stall else "BUMPER" if r.bumpers else r.intervention
    counts = " ".join(f"{k}:{v}" for k, v in sorted(r.safety.items()))
    head = now or "-"
    if rich and now:
        head = f"[{'bold red' if now in ('STALL', 'BUMPER') else 'yellow'}]{now}[/]"
    return f"{head} {counts}" if counts else head


def holds_text(r: RobotRow, *, rich: bool = False) -> str:
    """The current hold (LINK DOWN first), the counts by reason, a quorum still missing and a
    shortfall of the base, e.g. ``link odometry:1 link:2 short v0.40 w0.75``."""
    now = "LINK DOWN" if r.link == "down" else r.hold
    if now == "quorum":
        now = f"quorum {r.peers or 0}/{r.quorum}"
    head = now or "-"
    if rich and now:
        head = f"[{'bold red' if r.link == 'down' else 'yellow'}]{now}[/]"
    parts = [head] + [f"{k}:{v}" for k, v in sorted(r.holds.items())]
    if r.shortfall is not None:
        parts.append(f"short v{r.shortfall[0]:.2f} w{r.shortfall[1]:.2f}")
    return " ".join(parts)


def fleet_line(snap: FleetSnapshot) -> str:
    """ρ̄ (26), c_a (27), H (1) and what the observer itself rejected."""
    H = "n/a (no --config)" if snap.H is None else f"{snap.H:.4g}"
    own = ", ".join(f"{k}:{v}" for k, v in sorted(snap.rejected.items())) or "0"
    return (
        f"ρ̄ = {_num(snap.rho_bar, '.4f')} m   c_a = {_num(snap.c_a, '.4g')}   H = {H}   "
        f"rejected by monitor: {own}"
        + (f"   foreign config: {', '.join(snap.foreign)}" if snap.foreign else "")
        + (f"   suspected: {suspected_text(snap)}" if snap.suspected else "")
    )


def suspected_text(snap: FleetSnapshot) -> str:
    """``loop-5 by loop-1,loop-2; ...``: robots whose estimate their peers find disagreeing."""
    return "; ".join(f"{s} by {','.join(by)}" for s, by in snap.suspected.items())


def robot_line(r: RobotRow) -> str:
    """One robot as plain text: status, mode, position, ρ, neighbours, loop rate."""
    if r.pose is None:
        return f"  {r.robot}: {r.status}, no state yet"
    return (
        f"  {r.robot}: {r.status:7s} {r.mode or '-':8s} ({r.pose[0]:.2f}, {r.pose[1]:.2f}) "
        f"ρ {_num(r.rho, '.3f')} nbrs {','.join(r.neighbours) or '-'} {r.rate_hz:.1f} Hz"
        f" safety {safety_text(r)} holds {holds_text(r)}"
        + (f" suspects {','.join(r.suspects)}" if r.suspects else "")
    )


def lines(snap: FleetSnapshot, heading: str | None = None) -> str:
    """The table as plain text: the heading, one line per robot, the fleet line."""
    rows = [robot_line(r) for r in snap.robots]
    return "\n".join([heading or title(snap), *rows, "  " + fleet_line(snap)])
