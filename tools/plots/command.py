"""``adacov plot RUN --out DIR``: the paper's figures from a run (MCAP recording or sim/demo dir).

An ``adacov sim``/``adacov demo`` folder holds a RunTrace (trace.npz); an MCAP recording holds the
received states, resampled here at 10 Hz. The region and basis come from the recording's metadata
(``adacov record --config``) or ``--config``. Writes fig3.png (a)–(d), fig4.png (ρ̄ and c_a raw
and filtered), cost.png (H(t)), map.png (truth, cells, trajectories) and estimate.png.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", metavar="RUN", help="a .mcap recording or a sim/demo output folder")
    parser.add_argument("--out", required=True, metavar="DIR", help="folder for the PNG files")
    parser.add_argument(
        "--config", metavar="YAML", help="coverage (and truth) config, if the run does not hold it"
    )
    parser.add_argument(
        "--switch-times",
        metavar="S,S,...",
        help="switching times in seconds from the first state (default: from the truth config)",
    )
    parser.add_argument(
        "--epoch",
        type=float,
        metavar="UNIX_TIME",
        help="wall-clock time zero of the truth's switching times (default: from the recording, "
        "else the first state)",
    )
    parser.add_argument("--robot", metavar="ID", help="robot whose estimate is mapped (the first)")
    parser.add_argument(
        "--cutoff-hz", type=float, default=0.2, help="Fig. 4 low-pass cut-off (0.2 Hz)"
    )
    parser.add_argument("--h-every", type=float, default=1.0, metavar="S", help="H(t) step (1 s)")


class RunError(Exception):
    """A run that cannot be plotted (message says why); exit 2."""


def _config_sections(args: argparse.Namespace, metadata: Mapping[str, str]) -> dict[str, Any]:
    if args.config:
        from adacov.runtime.config import load_yaml

        raw = load_yaml(args.config)
        return {k: raw.get(k) for k in ("coverage", "truth")}
    return {k: json.loads(metadata[k]) if k in metadata else None for k in ("coverage", "truth")}


def trace_from_mcap(path: Path, args: argparse.Namespace) -> Any:
    """Recording -> (receive time, StateMsg) list -> RunTrace, with H(t) filled in."""
    from adacov.runtime.coverage_config import parse_coverage
    from adacov.runtime.truth import TrueDensity
    from adacov.tools.record.mcap_io import CONFIG_METADATA, read_mcap, recorded_states
    from adacov.tools.sim.trace import RunTrace

    contents = read_mcap(path)
    states = recorded_states(contents)
    if not states:
        raise RunError(f"{path}: no valid state message in the recording")
    sections = _config_sections(args, contents.metadata.get(CONFIG_METADATA, {}))
    if not sections["coverage"]:
        raise RunError(
            f"{path}: the recording holds no coverage config (region, basis): pass --config YAML"
        )
    params = parse_coverage(sections["coverage"], path="coverage")
    switch_times: list[float] = []
    true_a = None
    if sections["truth"]:
        truth = TrueDensity.from_config(sections["truth"], params.basis, path="truth")
        meta = contents.metadata.get(CONFIG_METADATA, {})
        epoch = args.epoch if args.epoch is not None else float(meta.get("epoch", "nan"))
        shift = epoch - states[0][0] if math.isfinite(epoch) else 0.0
        switch_times, true_a = shifted_switches(truth, shift)
    if args.switch_times:
        switch_times = [float(s) for s in args.switch_times.split(",") if s.strip()]
    trace = RunTrace.from_states(
        states,
        region=params.region.vertices,
        means=params.basis.means,
        sigma2=params.basis.sigma2,
        switch_times=switch_times,
        true_a=true_a,
        meta={"scenario": path.stem, "source": str(path), "truncated": contents.truncated},
    )
    fill_cost(trace, params, args.h_every)
    trace = trace.sliced(trace.first_full_sample(within_s=2.0))
    from adacov.tools.sim.quantities import trace_quantities

    q = trace_quantities(trace, params.Gamma, params.h)
    if q is not None:
        trace.set_quantities(q)
    return trace


def shifted_switches(truth: Any, shift_s: float) -> tuple[list[float], list[Any]]:
    """The truth's switching times on the trace's clock (``t + shift_s``) with their a(t_s);
    those before the first state collapse into the one holding at t = 0."""
    times = [t + shift_s for t in truth.switch_times]
    first = max([i for i, t in enumerate(times) if t <= 0.0], default=0)
    kept = list(range(first, len(times)))
    return [max(times[i], 0.0) for i in kept], [truth.a(truth.switch_times[i]) for i in kept]


def fill_cost(trace: Any, params: Any, every_s: float) -> str:
    """H(t) (1) every ``every_s``: with the true density when known, else the fleet's mean â."""
    import numpy as np

    against = "true" if trace.true_a else "estimated"
    step = int(round(every_s / max(float(np.median(np.diff(trace.t))), 1e-9)))
    trace.fill_cost(params.region, params.basis, step, lambda i: trace.true_a_at(float(trace.t[i])))
    trace.meta["H_against"] = against
    return against


def load_run(run: Path, args: argparse.Namespace) -> Any:
    from adacov.tools.sim.trace import RunTrace

    if run.is_dir():
        if (run / "trace.npz").is_file():
            return RunTrace.load(run)
        recordings = sorted(run.glob("*.mcap"))
        if recordings:
            return trace_from_mcap(recordings[0], args)
        raise RunError(f"{run}: neither trace.npz nor an .mcap recording in this folder")
    if run.suffix == ".mcap" and run.is_file():
        return trace_from_mcap(run, args)
    raise RunError(f"{run}: not an .mcap file or a sim/demo output folder")


def make_plots(trace: Any, out: Path, robot: str | None, cutoff_hz: float) -> list[Path]:
    from adacov.tools.plots.figures import plot_cost, plot_fig3, plot_map
    from adacov.tools.plots.paper import plot_lyapunov
    from adacov.tools.plots.recorded import plot_cost_estimated, plot_estimate, plot_fig4

    by_truth = trace.meta.get("H_against", "true" if trace.true_a else "estimated") == "true"
    lyap = plot_lyapunov(trace, out / "lyapunov.png")
    return ([] if lyap is None else [lyap]) + [
        plot_fig3(trace, out / "fig3.png"),
        plot_fig4(trace, out / "fig4.png", cutoff_hz),
        (plot_cost if by_truth else plot_cost_estimated)(trace, out / "cost.png"),
        plot_map(trace, out / "map.png"),
        plot_estimate(trace, out / "estimate.png", robot),
    ]


def run(args: argparse.Namespace) -> int:
    from adacov.runtime.config import ConfigError

    try:
        trace = load_run(Path(args.run), args)
        if args.robot is not None and args.robot not in trace.robot_ids:
            raise RunError(f"--robot {args.robot}: not in the run ({', '.join(trace.robot_ids)})")
    except (RunError, ConfigError, OSError) as exc:
        print(f"adacov plot: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    for path in make_plots(trace, out, args.robot, args.cutoff_hz):
        print(path)
    return 0
