"""A lock-step simulation split over two processes, one per core (``adacov sim --workers 2``).

Robots 0, 2, 4, ... tick in this process and the others in a spawned worker (``shares``), each
on its own LocalHub and clock, through the same per-robot code as ``sim.command.simulate``. After
every step the two exchange the state messages their robots published (as their field values:
one pickle per step, where the JSON codec cost 20x more and was run once per receiver) and the
worker's recorder rows. A ghost session per remote robot publishes each message on the local hub,
which hands it to every receiver as it hands a local one (validated once per process), and holds
its liveliness token, so a robot cannot tell a remote peer from a local one. Within a step a robot
sees the states its own process's robots published before it this step and every other state
from the step before (an unsynchronised fleet, as with one process); the run is deterministic
for a seed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing
import pickle
import queue
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np

from adacov.runtime.bus import Kind
from adacov.runtime.local_bus import LocalBus, LocalHub
from adacov.runtime.messages import StateMsg, alive_key, encode_state, robot_of
from adacov.tools.sim.culling import CulledHub, report_discs
from adacov.tools.sim.recorder import ROW_FIXED, Recorder, rejected_total, report_rows
from adacov.tools.sim.scenario import Scenario, SimClock, make_robot, robot_ids

#: processes the fleet is split over: this one (rank 0, which also records) and one worker
WORKERS = 2
#: robot ticks that recording one step costs this process (metrics, H at 1 Hz): its share of
#: robots is smaller by as many, so neither process waits for the other
RECORD_COST_TICKS = 2


def shares(n: int) -> tuple[list[int], list[int]]:
    """(this process's robots, the worker's): interleaved, this one holding RECORD_COST_TICKS
    fewer in a large fleet (and at least one)."""
    lead = max(1, min((n + 1) // 2, (n - RECORD_COST_TICKS) // 2))
    mine = list(range(0, 2 * lead, 2))
    return mine, [i for i in range(n) if i not in set(mine)]


#: seconds the worker may take to start (a new interpreter importing numpy, scipy, shapely)
START_TIMEOUT_S = 120.0


#: what crosses the pipe for one state: (key, the payload bytes of a ``put``, or the field
#: values of a published StateMsg)
Sent = tuple[str, bytes | tuple[Any, ...]]
_FIELDS = tuple(f.name for f in dataclasses.fields(StateMsg))


class _TeeBus(LocalBus):
    """A LocalBus that also keeps every state it publishes, for the other process."""

    def __init__(self, hub: LocalHub, outbox: list[Sent]) -> None:
        super().__init__(hub)
        self.outbox = outbox

    def put(self, key: str, payload: bytes, *, kind: Kind = "state") -> None:
        super().put(key, payload, kind=kind)
        if kind == "state":
            self.outbox.append((key, payload))

    def publish(self, key: str, msg: Any, encode: Callable[[Any], bytes]) -> None:
        """In-process receivers get the message; the other process gets its field values (not
        what the receivers cached on it), rebuilt there into an equal message."""
        super().publish(key, msg, encode)
        if type(msg) is StateMsg:
            self.outbox.append((key, tuple([getattr(msg, f) for f in _FIELDS])))
        else:
            self.outbox.append((key, encode(msg)))


class _Part:
    """This process's share of the fleet: its robots on tee buses, a ghost per remote robot."""

    def __init__(self, scen: Scenario, seed: int, rank: int, culling: bool = False) -> None:
        self.clock = SimClock()
        self.fleet, self.dt = scen.fleet, scen.params.dt
        hub_type = CulledHub if culling else LocalHub
        self.hub = hub_type(clock=self.clock, latency_s=scen.latency_s, loss=scen.loss, seed=seed)
        self.culling = culling
        starts = scen.start_poses(seed)
        self.ids = robot_ids(len(starts))
        self.own = shares(len(self.ids))[rank]
        self.outbox: list[Sent] = []
        self.robots, self.bases = [], []
        self.ghosts: dict[str, LocalBus] = {}
        self.index = {rid: i for i, rid in enumerate(self.ids)}
        mine = set(self.own)
        for i, rid in enumerate(self.ids):  # tracked by the culling hub in fleet order
            if i in mine:
                bus: LocalBus = _TeeBus(self.hub, self.outbox)
                robot, base = make_robot(scen, seed, i, rid, self.clock, bus)
                self.robots.append(robot)
                self.bases.append(base)
            else:
                bus = self.ghosts[rid] = LocalBus(self.hub)
                bus.open()
                bus.declare_token(alive_key(scen.fleet, rid))
            if culling:
                self.hub.track(bus)
        for robot in self.robots:
            robot.open()
        # every robot's position at the last step (the other process's from its states) and
        # this process's cell radii: the culling discs; a ghost receives nothing (radius 0)
        self.positions = np.array([p[:2] for p in starts], dtype=np.float64)
        self.radii = np.zeros(len(starts))
        self.u_max = 0.0
        self.stepped = False
        if culling:  # the first step's discs: this process's robots tick in fleet order
            self.hub.begin(self.positions, self.own, scen.params.region)

    def step(self, k: int, dt: float) -> tuple[list[Sent], np.ndarray, float]:
        """Tick this process's robots at step k; (their states, recorder rows, fastest |u|)."""
        self.clock.t = k * dt
        self.hub.pump()
        reports = [robot.tick() for robot in self.robots]
        rows = report_rows(reports, [b.true_pose for b in self.bases])
        if self.culling:
            P, R, self.u_max = report_discs(reports)
            self.positions[self.own], self.radii[self.own] = P, R
        self.stepped = True
        sent = list(self.outbox)
        self.outbox.clear()
        return sent, rows, self.u_max

    def deliver(self, states: list[Sent], u_max: float = 0.0) -> None:
        """The other process's states of this step, published by their ghosts on the local hub
        (a payload put as bytes stays bytes); then, when culling, the discs of the next step
        from both processes' positions of this one (``u_max``: the other's fastest |u|)."""
        for key, data in states:
            ghost = self.ghosts[robot_of(key)]
            if isinstance(data, bytes):
                ghost.put(key, data)
                continue
            msg = StateMsg(*data)
            ghost.publish(key, msg, self._encode)
            self.positions[self.index[msg.robot]] = msg.pose[:2]
        if self.culling and self.stepped:
            u = max(self.u_max, u_max)
            self.hub.update(self.positions, self.radii, u, self.dt, receivers=self.own)

    def _encode(self, msg: StateMsg) -> bytes:
        return encode_state(self.fleet, msg)

    def rejected(self) -> dict[str, int]:
        return rejected_total(self.robots)

    def close(self) -> None:
        for robot in self.robots:
            robot.close()
        for ghost in self.ghosts.values():
            ghost.close()


def _worker(scen: Scenario, seed: int, ticks: int, culling: bool, conn: Any) -> None:
    """The spawned process: build rank 1, then per step receive, tick, send; errors are sent."""
    try:
        part = _Part(scen, seed, rank=1, culling=culling)
        conn.send(("ready", None))
        dt = scen.params.dt
        cpu0 = time.process_time()
        for k in range(ticks):
            theirs = conn.recv()  # the leader's (states, fastest |u|) of step k - 1
            if theirs is None:  # the leader stopped early
                break
            part.deliver(*theirs)
            conn.send(("step", part.step(k, dt)))
        misses = getattr(part.hub, "misses", 0)
        conn.send(("done", (part.rejected(), time.process_time() - cpu0, misses)))
        part.close()
    except BaseException:
        with contextlib.suppress(OSError):  # the leader may be gone already
            conn.send(("error", traceback.format_exc()))
    finally:
        conn.close()


class _Sender:
    """Sends the leader's messages on a thread of their own, in order: the leader goes on to
    receive the worker's step while its own (maybe larger than the socket buffers) is still
    being written, so neither side ever waits in send() for the other, and the worker starts
    step k + 1 while the leader records step k, whatever the fleet's size."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self.queue: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, name="sim-split-send", daemon=True)
        self.thread.start()

    def send(self, obj: Any) -> None:
        self.queue.put(pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))

    def _run(self) -> None:
        while (blob := self.queue.get()) is not None:
            try:
                self.conn.send_bytes(blob)
            except BaseException as exc:  # the worker is gone: the receiving side reports it
                self.error = exc
                return

    def close(self) -> None:
        self.queue.put(None)
        self.thread.join(timeout=10.0)


def expect_reply(conn: Any, kind: str) -> Any:
    """The value of the worker's next ``(kind, value)`` message; its traceback raised here."""
    tag, value = conn.recv()
    if tag == "error":
        raise RuntimeError(f"simulation worker failed:\n{value}")
    if tag != kind:
        raise RuntimeError(f"simulation worker sent {tag!r}, expected {kind!r}")
    return value


def simulate_split(
    scen: Scenario,
    seed: int,
    recorder_for: Callable[[Any, int], Recorder],
    progress: Callable[[int, int], None] | None = None,
    culling: bool = False,
) -> tuple[Recorder, float, float, int]:
    """Run the scenario over two processes; returns (filled recorder, wall s, CPU s, culling
    misses of both processes).

    ``recorder_for(fleet_info, ticks)`` makes the Recorder; ``fleet_info.robots`` carries every
    robot's id and (at the end) the rejection counts of both processes. CPU time is both
    processes' over the stepping loop. ``culling``: each process's hub culls deliveries
    (``sim.culling``) by discs from both processes' positions.
    """
    from types import SimpleNamespace

    dt = scen.params.dt
    ticks = int(round(scen.duration_s / dt))
    # first: a bad scenario fails before any process starts
    part = _Part(scen, seed, rank=0, culling=culling)
    n = len(part.ids)
    ctx = multiprocessing.get_context("spawn")  # never fork a process that may hold threads
    here, there = ctx.Pipe()
    worker = ctx.Process(target=_worker, args=(scen, seed, ticks, culling, there), daemon=True)
    worker.start()
    there.close()
    holders = [
        SimpleNamespace(robot_id=r, validator=SimpleNamespace(rejected={})) for r in part.ids
    ]
    rec = recorder_for(SimpleNamespace(robots=holders), ticks)
    sender = _Sender(here)
    try:
        if not here.poll(START_TIMEOUT_S):
            raise RuntimeError("simulation worker did not start")
        expect_reply(here, "ready")
        wall0, cpu0 = time.perf_counter(), time.process_time()
        rows = np.zeros((n, ROW_FIXED + scen.params.basis.m))
        theirs_at = np.array(shares(n)[1], dtype=np.intp)
        sender.send(([], 0.0))  # step 0: nothing from this side yet
        for k in range(ticks):
            mine, my_rows, my_u = part.step(k, dt)  # the worker ticks step k meanwhile
            if k + 1 < ticks:  # on the sender's thread, while this one waits for the worker
                sender.send((mine, my_u))
            theirs, their_rows, their_u = expect_reply(here, "step")
            part.deliver(theirs, their_u)
            rows[part.own] = my_rows
            rows[theirs_at] = their_rows
            rec.record_rows(k, rows)
            if progress is not None and (k % 10 == 9 or k == ticks - 1):
                progress(k + 1, ticks)
        rejected_there, cpu_there, misses_there = expect_reply(here, "done")
        wall_s, cpu_s = time.perf_counter() - wall0, time.process_time() - cpu0 + cpu_there
    except EOFError as exc:
        raise RuntimeError(f"simulation worker exited (code {worker.exitcode})") from exc
    except BaseException:
        sender.send(None)  # tell a live worker to stop; a dead one cannot hear
        raise
    finally:
        part_rejected = part.rejected()
        part.close()
        worker.join(timeout=10.0)
        if worker.is_alive():
            worker.terminate()
        sender.close()  # after the worker: a send blocked on a stuck worker fails with it
        here.close()
    total = dict(Counter(part_rejected) + Counter(rejected_there))
    holders[0].validator.rejected = total  # Recorder.finish sums them: the total rides on one
    return rec, wall_s, cpu_s, getattr(part.hub, "misses", 0) + misses_there
