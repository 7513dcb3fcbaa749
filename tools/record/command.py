"""``adacov record --out run.mcap``: every state (and command) message of the fleet into MCAP.

Zenoh callbacks only queue (receive time, key, payload); the main thread writes and flushes at
least every 0.5 s, so SIGKILL loses at most that much (tools/recording.py). With ``--config`` the
coverage config goes into the file as metadata, so ``adacov plot`` can rebuild cells and H from it.
"""

from __future__ import annotations

import argparse
import json
import queue
import signal
import sys
import time
from typing import Any

from adacov.tools.ops.bus import add_bus_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="FILE.mcap", help="file to write")
    add_bus_arguments(parser)
    parser.add_argument(
        "--duration", type=float, default=None, metavar="S", help="stop after S seconds"
    )
    parser.add_argument(
        "--flush", type=float, default=0.5, metavar="S", help="flush period, <= 1 s (0.5)"
    )
    parser.add_argument(
        "--epoch",
        type=float,
        metavar="UNIX_TIME",
        help="time zero of the run's truth (the daemons' --epoch), kept for adacov plot",
    )
    parser.add_argument(
        "--foxglove",
        nargs="?",
        const="127.0.0.1:8765",
        metavar="HOST:PORT",
        help="also serve the fleet live to Foxglove/Lichtblick (needs adacov[foxglove])",
    )


def config_metadata(cfg: Any, epoch: float | None = None) -> dict[str, dict[str, str]]:
    """MCAP metadata describing the run: fleet, coverage/truth sections and epoch when known."""
    meta = {"fleet": cfg.fleet}
    if epoch is not None:
        meta["epoch"] = repr(epoch)
    if cfg.coverage is not None:
        meta["coverage"] = json.dumps(cfg.coverage)
    if cfg.truth is not None:
        meta["truth"] = json.dumps(cfg.truth)
    from adacov.tools.record.mcap_io import CONFIG_METADATA

    return {CONFIG_METADATA: meta}


def run(args: argparse.Namespace) -> int:
    from adacov.runtime.config import parse_or_exit
    from adacov.runtime.messages import cmd_expr, state_expr
    from adacov.tools.ops.bus import load_ops_config, open_bus
    from adacov.tools.record.mcap_io import McapRecorder

    cfg = parse_or_exit(lambda: load_ops_config(args))
    parse_or_exit(cfg.coverage_params)  # the metadata must be a config the plot can use
    bridge = _bridge(args, cfg) if args.foxglove else None
    inbox: queue.SimpleQueue[tuple[float, str, bytes]] = queue.SimpleQueue()

    def on_message(key: str, payload: bytes) -> None:
        inbox.put((time.time(), key, payload))

    stop = {"now": False}

    def on_signal(signum: int, frame: Any) -> None:
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    recorder = McapRecorder(args.out, flush_s=args.flush, metadata=config_metadata(cfg, args.epoch))
    end = None if args.duration is None else time.monotonic() + args.duration
    try:
        with recorder, open_bus(cfg) as bus:
            bus.subscribe(state_expr(cfg.fleet), on_message)
            bus.subscribe(cmd_expr(cfg.fleet), on_message)
            print(f"recording fleet '{cfg.fleet}' to {args.out}", file=sys.stderr, flush=True)
            while not stop["now"] and (end is None or time.monotonic() < end):
                _drain(inbox, recorder, bridge)
            _drain(inbox, recorder, bridge, block=False)
    except OSError as exc:
        if recorder.error is None and exc.filename is None:
            raise  # not the file's: the tool's guard reports it
        print(f"adacov record: {write_failure(args.out, recorder, exc)}", file=sys.stderr)
        return 1
    finally:
        if bridge is not None:
            bridge.close()
    if recorder.error is not None:  # the summary did not fit at close
        print(
            f"adacov record: {write_failure(args.out, recorder, recorder.error)}", file=sys.stderr
        )
        return 1
    print(f"{recorder.count} messages in {args.out}", file=sys.stderr)
    return 0


def write_failure(out: str, recorder: Any, exc: OSError) -> str:
    """One line: what failed, how many messages are safe, and how the file ends."""
    what = exc.strerror or str(exc)
    if recorder.summary_written:
        ending = "summary written"
    elif recorder.ended_at is not None:
        ending = f"closed after the last whole message at byte {recorder.ended_at}, no summary"
    else:
        ending = "nothing could be written, no file left"
    return f"{out}: {what}: stopped after {recorder.count} messages; {ending}"


def _drain(inbox: Any, recorder: Any, bridge: Any, *, block: bool = True) -> None:
    try:
        item = inbox.get(timeout=0.1) if block else inbox.get_nowait()
        while True:
            recorder.write(*item)
            if bridge is not None:
                bridge.on_state(*item)
            item = inbox.get_nowait()
    except queue.Empty:
        recorder.flush()  # the time-based flush also runs when nothing arrives


def _bridge(args: argparse.Namespace, cfg: Any) -> Any:
    from adacov.runtime.config import parse_or_exit
    from adacov.tools.record.foxglove import FoxgloveBridge, require_foxglove

    try:
        require_foxglove()
    except ImportError as exc:
        print(exc, file=sys.stderr)
        raise SystemExit(2) from exc
    host, _, port = args.foxglove.rpartition(":")
    params = parse_or_exit(cfg.coverage_params)
    bridge = FoxgloveBridge(cfg.fleet, params=params, host=host or "127.0.0.1", port=int(port))
    bridge.open()
    return bridge
