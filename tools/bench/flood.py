"""``adacov bench flood``: four loopback daemons over zenoh on 127.0.0.1 under hostile input.

A flooder process (``bench.flooder``) connects straight to the daemons and puts, per case: 20,000
junk messages/s on state keys of made-up ids, the same on the real robots' keys, twelve
well-formed 12 MB states (one a second) and 10 MiB junk payloads (two a second). Plain TCP: the
flooder is an outsider. ``--security``: mutual TLS with the access control, and the flooder holds
the certificate of robot ``loop-5`` (in the fleet's roster, no daemon): its puts on other keys are
denied by each daemon's rules, its own key reaches the daemons' checks. Measured per daemon from
its published states over the case and 3 s after: latched faults, real peers lost (states with
fewer than 3 fresh peers), period error p99 and RSS growth (from /proc).
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from adacov.tools.bench.fleet import pooled_loop_stats, rss_mb

FLEET, N, FLOODER = "flood", 4, "loop-5"
AFTER_S = 3.0  # measured on after the flooder stops: a late fault or a peer lost afterwards
MIB = 1 << 20


@dataclass(frozen=True)
class Case:
    name: str
    kind: str  # the flooder's case: junk, payload, big_junk
    keys: str  # ghost (made-up ids), real (the four daemons' ids), own (the flooder's id)
    rate_hz: float
    duration_s: float
    size_bytes: int = 128


def cases(secure: bool, quick: bool) -> list[Case]:
    """The issue's flood cases; with security the large ones go on the flooder's own key."""
    big = "own" if secure else "ghost"
    d = 3.0 if quick else 10.0
    out = [
        Case("no flood (baseline)", "none", "ghost", 0.0, d),
        Case("20k junk/s, made-up ids", "junk", "ghost", 20000.0, d),
        Case("20k junk/s, real ids", "junk", "real", 20000.0, d),
    ]
    if secure:
        out.append(Case("20k junk/s, own key", "junk", "own", 20000.0, d))
    out += [
        Case("12 MB well-formed states, 1/s", "payload", big, 1.0, 4.0 if quick else 12.0),
        Case("10 MiB junk, 2/s", "big_junk", big, 2.0, 4.0 if quick else 12.0, 10 * MIB),
    ]
    return out


class FloodFleet:
    """Four daemons seeded by the bench's observer session, plus what a flooder needs."""

    def __init__(self, folder: Path, secure: bool) -> None:
        from adacov.tools.demo.fleet import Processes, free_ports

        self.folder, self.secure = folder, secure
        self.seed = free_ports(1)[0]
        self.ids = [f"loop-{i + 1}" for i in range(N)]
        self.config, self.listen = self._write()
        self.procs = Processes(folder / "logs")

    def _write(self) -> tuple[Path, dict[str, str]]:
        from adacov.tools.demo.fleet import (
            endpoint,
            fleet_config,
            free_ports,
            make_fleet_ca,
            write_config,
        )

        security = None
        if self.secure:
            make_fleet_ca(self.folder / "certs", FLEET, [*self.ids, FLOODER])
            security = {"dir": "certs", "robots": [*self.ids, FLOODER]}
        seeds = [endpoint(self.seed, secure=self.secure)]
        cfg = fleet_config(
            n=N, ports=free_ports(N), seeds=seeds, fleet=FLEET, security=security, switch_at_s=None
        )
        listen = {r: c["bus"]["listen"][0] for r, c in cfg["robots"].items()}
        return write_config(self.folder / f"{FLEET}.yaml", cfg), listen

    def observer(self) -> Any:
        from adacov.tools.demo.fleet import LAB_M, observer_bus
        from adacov.tools.ops.observer import Observer

        certs = self.folder / "certs" if self.secure else None
        roster = [*self.ids, FLOODER]
        bus = observer_bus(self.seed, certs=certs, fleet=FLEET, robots=roster)
        return Observer(bus, FLEET, LAB_M)

    def start(self) -> None:
        from adacov.tools.demo.fleet import daemon_cmd

        for r in self.ids:
            self.procs.start(r, daemon_cmd(self.config, r))

    def pids(self) -> dict[str, int]:
        return {r: self.procs.procs[r].pid for r in self.ids}

    def flooder_spec(self, case: Case, payload_file: Path | None) -> dict[str, Any]:
        keys = {
            "ghost": [f"adacov/{FLEET}/state/ghost-{i}" for i in range(200)],
            "real": [f"adacov/{FLEET}/state/{r}" for r in self.ids],
            "own": [f"adacov/{FLEET}/state/{FLOODER}"],
        }[case.keys]
        spec: dict[str, Any] = {
            "fleet": FLEET,
            "connect": list(self.listen.values()),
            "case": case.kind,
            "keys": keys,
            "rate_hz": case.rate_hz,
            "duration_s": case.duration_s,
            "size_bytes": case.size_bytes,
            "payload_file": str(payload_file) if payload_file else None,
        }
        if self.secure:
            spec |= {"certs": str(self.folder / "certs"), "identity": FLOODER}
            spec["robots"] = [*self.ids, FLOODER]
        return spec


def big_state(template: bytes, robot: str, size_bytes: int) -> bytes:
    """A well-formed state of ``robot`` (every field of a real one) about ``size_bytes`` long:
    its a_hat list is what makes it big."""
    msg = json.loads(template)
    entry = 1.0 / 3.0  # 18 digits and a comma: ~20 bytes per entry
    msg |= {"robot": robot, "seq": 1, "a_hat": [entry] * (size_bytes // 20)}
    return json.dumps(msg, separators=(",", ":")).encode()


class RssSampler:
    """Each daemon's RSS before a case and its peak while it runs (sampled every 0.25 s)."""

    def __init__(self, pids: dict[str, int]) -> None:
        self.pids = pids
        self.before = {r: rss_mb(p) for r, p in pids.items()}
        self.peak = dict(self.before)

    def sample(self) -> None:
        for r, p in self.pids.items():
            # a daemon that died: its absence shows in the states and the exit code
            with contextlib.suppress(FileNotFoundError, ProcessLookupError):
                self.peak[r] = max(self.peak[r], rss_mb(p))

    def sample_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.sample()
            time.sleep(0.25)


def run_flooder(spec: dict[str, Any], workdir: Path, rss: RssSampler) -> dict[str, float]:
    """The flooder as a child process; RSS sampled until it is done; its JSON line back."""
    spec_file = workdir / "flood-spec.json"
    spec_file.write_text(json.dumps(spec))
    cmd = [sys.executable, "-m", "adacov.tools.bench.flooder", str(spec_file)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + float(spec["duration_s"]) + 120.0
    while proc.poll() is None and time.monotonic() < deadline:
        rss.sample()
        time.sleep(0.25)
    if proc.poll() is None:
        proc.kill()
    out, err = proc.communicate()
    if proc.returncode != 0 or not out.strip():
        raise RuntimeError(f"flooder failed ({proc.returncode}): {err.strip()[-400:]}")
    return dict(json.loads(out.strip().splitlines()[-1]))


def per_daemon(states: list[Any], robot: str, rss: RssSampler) -> dict[str, Any]:
    mine = [m for m in states if m.robot == robot]
    first, last = (mine[0].rejected, mine[-1].rejected) if mine else ({}, {})
    rejected = {k: v - first.get(k, 0) for k, v in last.items() if v - first.get(k, 0)}
    stats = pooled_loop_stats(mine, 0.1)
    return {
        "states": len(mine),
        "fault_states": sum(m.mode == "fault" for m in mine),
        "peers_min": min((m.peers for m in mine), default=0),
        "peer_lost_states": sum(m.peers < N - 1 for m in mine),
        "period_err_p99_ms": stats["period_err_p99_ms"],
        "period_err_max_ms": stats["period_err_max_ms"],
        "rss_growth_mb": rss.peak[robot] - rss.before[robot],
        "rejected": rejected,
    }


def run_case(fleet: FloodFleet, obs: Any, case: Case, workdir: Path) -> dict[str, Any]:
    from adacov.runtime.messages import encode_state

    rss = RssSampler(fleet.pids())
    flood: dict[str, float] = {"sent": 0.0, "rate_hz": 0.0}
    if case.kind == "none":
        t0 = time.monotonic()
        rss.sample_for(case.duration_s)
        t1 = time.monotonic()
    else:
        payload = None
        if case.kind == "payload":
            template = encode_state(FLEET, obs.fresh()[fleet.ids[0]])
            robot = FLOODER if case.keys == "own" else "ghost-1"
            payload = workdir / "big-state.json"
            payload.write_bytes(big_state(template, robot, 12_000_000))
        flood = run_flooder(fleet.flooder_spec(case, payload), workdir, rss)
        t0, t1 = flood["t_start"], flood["t_end"]
    rss.sample_for(AFTER_S)
    states = [m for t, _, m in obs.since(t0) if t <= t1 + AFTER_S]
    daemons = {r: per_daemon(states, r, rss) for r in fleet.ids}
    alive = all(p.poll() is None for p in fleet.procs.procs.values())
    return {"flood": flood, "daemons": daemons, "alive": alive, "load_avg": os.getloadavg()[0]}


def _recover(fleet: FloodFleet, obs: Any, result: dict[str, Any]) -> None:
    """A latched fault would spoil the next case: clear and start the fleet again."""
    from adacov.runtime.commands import CommandMsg, encode_command
    from adacov.runtime.messages import cmd_key

    if any(d["fault_states"] for d in result["daemons"].values()):
        for command in ("clear", "start"):
            msg = CommandMsg(command, None, sender="bench", stamp_s=time.time())
            obs.bus.put(cmd_key(FLEET), encode_command(FLEET, msg), kind="cmd")
            time.sleep(0.5)


def measure(secure: bool, quick: bool, workdir: Path) -> dict[str, Any]:
    fleet = FloodFleet(workdir / ("tls" if secure else "plain"), secure)
    out: dict[str, Any] = {}
    with fleet.observer() as obs:
        try:
            fleet.start()
            ready = obs.wait_for(
                lambda s: len(s) == N and all(m.peers == N - 1 for m in s.values()), 90.0
            )
            if ready is None:
                raise RuntimeError(f"the fleet did not form: {fleet.procs.log_text(fleet.ids[0])}")
            time.sleep(11.0)  # start-up leaves the loops' statistics; RSS settles
            for case in cases(secure, quick):
                out[case.name] = run_case(fleet, obs, case, fleet.folder)
                _recover(fleet, obs, out[case.name])
        finally:
            codes = fleet.procs.stop_all(timeout_s=5.0)
    out["exit_codes"] = codes
    return out


def _rows(mode: str, name: str, r: dict[str, Any], case: Case) -> list[tuple[str, Any, str, str]]:
    d = r["daemons"].values()
    label = f"{mode}, {name}"
    rate_target = f"{case.rate_hz:g}" if case.rate_hz else ""
    return [
        (f"{label}: rate achieved", r["flood"]["rate_hz"], "msg/s", rate_target),
        (f"{label}: daemons latched in fault", sum(x["fault_states"] > 0 for x in d), "", "0"),
        (f"{label}: states with a real peer lost", sum(x["peer_lost_states"] for x in d), "", "0"),
        (
            f"{label}: period error p99 (worst daemon)",
            max(x["period_err_p99_ms"] for x in d),
            "ms",
            "<= 10",
        ),
        (f"{label}: RSS growth (worst daemon)", max(x["rss_growth_mb"] for x in d), "MB", "<= 20"),
        (f"{label}: load average", r["load_avg"], "", ""),
    ]


def run(quick: bool, *, security: bool = False) -> dict[str, Any]:
    """Plain TCP with an outsider flooding; ``security``: then mutual TLS with a robot's
    certificate flooding."""
    rows: list[tuple[str, Any, str, str]] = []
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="adacov-bench-flood-") as tmp:
        for secure in (False, True) if security else (False,):
            mode = "TLS+ACL" if secure else "plain"
            results[mode] = measure(secure, quick, Path(tmp))
            for case in cases(secure, quick):
                rows += _rows(mode, case.name, results[mode][case.name], case)
    return {"rows": rows, "json": results}
