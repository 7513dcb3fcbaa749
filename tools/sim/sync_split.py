"""The synchronous simulator over two processes, one per core (``adacov sim --workers 2``).

This process (the leader, which also records) and a spawned worker each own part of the fleet
(``lead_share``): its drivers and estimators. Every step the worker sends its robots' poses, their
estimates of the last step and its rows of the last step; the leader answers with its own poses
and estimates. Both then know every position of this step and every estimate of the last one,
which is all a synchronous step reads (``sim.synchronous``), so the run equals the one-process
run: each robot's computation depends on its own inputs only.
"""

from __future__ import annotations

import multiprocessing
import time
import traceback
from collections.abc import Callable
from typing import Any

import numpy as np

from adacov.tools.sim.recorder import Recorder
from adacov.tools.sim.scenario import Scenario
from adacov.tools.sim.split import expect_reply
from adacov.tools.sim.synchronous import SyncFleet, fleet_holders

#: the leader's share of the robots: it also records (rows, metrics, H at 1 Hz)
LEAD_SHARE = 0.47
#: seconds the worker may take to start (a new interpreter importing numpy, scipy, shapely)
START_TIMEOUT_S = 120.0


def lead_share(n: int) -> tuple[list[int], list[int]]:
    """(the leader's robots, the worker's): interleaved, the leader holding LEAD_SHARE of them
    (at least one each)."""
    lead = min(n - 1, max(1, round(LEAD_SHARE * n)))
    step = n / lead
    mine = sorted({min(n - 1, int(j * step)) for j in range(lead)})
    return mine, [i for i in range(n) if i not in set(mine)]


def _worker(scen: Scenario, seed: int, ticks: int, conn: Any) -> None:
    """The worker's loop: sense, send (poses, estimates, last rows), receive, act."""
    try:
        fleet = SyncFleet(scen, seed, lead_share(len(scen.start_poses(seed)))[1])
        conn.send(("ready", None))
        cpu0 = time.process_time()
        rows = np.zeros((0, 0))
        for k in range(ticks):
            poses, phi = fleet.sense(k)
            conn.send(("step", (poses, fleet.estimate.a_hat, rows)))
            reply = conn.recv()
            if reply is None:
                return  # the leader stopped
            fleet.a_all[reply[0]] = reply[2]
            everyone = np.empty((len(fleet.a_all), 3))
            everyone[fleet.own], everyone[reply[0]] = poses, reply[1]
            tick = fleet.act(everyone, phi)
            fleet.a_all[fleet.own] = tick.estimate.a_hat
            rows = fleet.rows(tick)
        conn.send(("done", (rows, time.process_time() - cpu0)))
    except Exception:
        conn.send(("error", traceback.format_exc()))
    finally:
        conn.close()


def simulate_sync_split(
    scen: Scenario,
    seed: int,
    recorder_for: Callable[[Any, int], Recorder],
    progress: Callable[[int, int], None] | None = None,
) -> tuple[Recorder, float, float]:
    """Run the scenario over two processes; (filled recorder, wall s, CPU s of both)."""
    ticks = int(round(scen.duration_s / scen.params.dt))
    fleet = SyncFleet(scen, seed, lead_share(len(scen.start_poses(seed)))[0])
    theirs = np.array(lead_share(len(fleet.ids))[1], dtype=np.intp)
    ctx = multiprocessing.get_context("spawn")  # never fork a process that may hold threads
    here, there = ctx.Pipe()
    worker = ctx.Process(target=_worker, args=(scen, seed, ticks, there), daemon=True)
    worker.start()
    there.close()
    rec = recorder_for(fleet_holders(fleet.ids), ticks)
    rows = np.zeros((len(fleet.ids), rec.a_hat.shape[2] + 10))
    try:
        if not here.poll(START_TIMEOUT_S):
            raise RuntimeError("simulation worker did not start")
        expect_reply(here, "ready")
        wall0, cpu0 = time.perf_counter(), time.process_time()
        for k in range(ticks):
            poses, phi = fleet.sense(k)
            their_poses, their_a, their_rows = expect_reply(here, "step")
            here.send((fleet.own, poses, fleet.estimate.a_hat))
            if k > 0:  # step k - 1 is complete now
                rows[theirs] = their_rows
                rec.record_rows(k - 1, rows)
                _progress(progress, k, ticks)
            fleet.a_all[theirs] = their_a
            everyone = np.empty((len(fleet.ids), 3))
            everyone[fleet.own], everyone[theirs] = poses, their_poses
            tick = fleet.act(everyone, phi)
            fleet.a_all[fleet.own] = tick.estimate.a_hat
            rows[fleet.own] = fleet.rows(tick)
        their_rows, cpu_there = expect_reply(here, "done")
        rows[theirs] = their_rows
        rec.record_rows(ticks - 1, rows)
        _progress(progress, ticks, ticks)
        wall_s, cpu_s = time.perf_counter() - wall0, time.process_time() - cpu0 + cpu_there
    except EOFError as exc:
        raise RuntimeError(f"simulation worker exited (code {worker.exitcode})") from exc
    except BaseException:
        if worker.is_alive():
            here.send(None)  # tell the worker to stop
        raise
    finally:
        fleet.close()
        worker.join(timeout=10.0)
        if worker.is_alive():
            worker.terminate()
        here.close()
    return rec, wall_s, cpu_s


def _progress(progress: Callable[[int, int], None] | None, k: int, ticks: int) -> None:
    if progress is not None and (k % 10 == 0 or k == ticks):
        progress(k, ticks)
