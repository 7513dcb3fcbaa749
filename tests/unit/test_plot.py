"""`adacov plot`: from an MCAP recording or a trace folder to PNGs that are not blank."""

from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from adacov.runtime.coverage_config import parse_coverage
from adacov.runtime.messages import StateMsg, encode_state, state_key
from adacov.tools.cli import main
from adacov.tools.plots.paper import unwrapped
from adacov.tools.plots.recorded import estimate_figure, fig4_figure, lowpass
from adacov.tools.record.mcap_io import CONFIG_METADATA, McapRecorder
from adacov.tools.sim.trace import RunTrace

FLEET = "lab"
COVERAGE = {
    "region": [[0, 0], [4.7, 0], [4.7, 6.6], [0, 6.6]],
    "basis": {"grid": [4, 4], "sigma2": 0.7},
    "dt": 0.1,
}
TRUTH = {
    "kind": "light_sources",
    "sources": [{"at": 0.0, "source": [1.2, 1.6]}, {"at": 6.0, "source": [3.5, 5.0]}],
}
ROBOTS = ("r1", "r2", "r3", "r4")


def synthetic_states(m: int, seconds: float = 12.0) -> list[tuple[float, StateMsg]]:
    """Four robots spiralling towards fixed goals with noisy rho, 10 Hz, a shared slow estimate."""
    rng = np.random.default_rng(1)
    goals = np.array([[1.0, 1.5], [3.5, 1.5], [1.0, 5.0], [3.5, 5.0]])
    out = []
    for k in range(int(seconds * 10)):
        t = 1.7e9 + 0.1 * k
        for j, r in enumerate(ROBOTS):
            decay = math.exp(-0.4 * (k % 60) / 10)
            pos = goals[j] + decay * np.array([0.5, 0.4])
            a_hat = tuple(0.1 + 0.5 * (1 - decay) + 0.05 * j * decay + 0.01 * i for i in range(m))
            msg = StateMsg(
                robot=r,
                seq=k,
                stamp_s=t,
                pose=(float(pos[0]), float(pos[1]), 0.3 * decay),
                velocity=(0.1 * decay, 0.0),
                a_hat=a_hat,
                centroid=(float(goals[j][0]), float(goals[j][1])),
                rho=float(0.64 * decay + abs(rng.normal(0, 0.03))),
                alpha=float(rng.normal(0, 0.3)),
                theta=0.1,
                mode="running",
            )
            out.append((t + 0.001 * j, msg))
    return out


def record_run(path: Path, with_config: bool = True) -> None:
    params = parse_coverage(COVERAGE)
    meta = {"fleet": FLEET}
    if with_config:
        meta |= {"coverage": json.dumps(COVERAGE), "truth": json.dumps(TRUTH)}
    with McapRecorder(path, fsync=False, metadata={CONFIG_METADATA: meta}) as rec:
        for t, msg in synthetic_states(params.basis.m):
            rec.write(t, state_key(FLEET, msg.robot), encode_state(FLEET, msg))


def assert_not_blank(png: Path) -> None:
    img = mpimg.imread(png)
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 500
    assert float(img[..., :3].std()) > 0.05  # lines, text and colour, not one flat colour


def test_plot_an_mcap_recording_writes_every_figure(tmp_path: Path) -> None:
    run = tmp_path / "run.mcap"
    record_run(run)
    out = tmp_path / "plots"
    assert main(["plot", str(run), "--out", str(out), "--robot", "r2"]) == 0
    names = sorted(p.name for p in out.glob("*.png"))
    assert names == ["cost.png", "estimate.png", "fig3.png", "fig4.png", "lyapunov.png", "map.png"]
    for png in out.glob("*.png"):
        assert_not_blank(png)


def test_a_recording_without_coverage_config_needs_one(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    run = tmp_path / "bare.mcap"
    record_run(run, with_config=False)
    assert main(["plot", str(run), "--out", str(tmp_path / "p")]) == 2
    assert "--config" in capsys.readouterr().err
    cfg = tmp_path / "lab.yaml"
    cfg.write_text(json.dumps({"coverage": COVERAGE}))  # JSON is YAML
    assert main(["plot", str(run), "--out", str(tmp_path / "p"), "--config", str(cfg)]) == 0
    assert (tmp_path / "p" / "cost.png").is_file()


def test_plot_a_trace_folder(tmp_path: Path) -> None:
    params = parse_coverage(COVERAGE)
    trace = RunTrace.from_states(
        synthetic_states(params.basis.m, 6.0),
        region=params.region.vertices,
        means=params.basis.means,
        sigma2=params.basis.sigma2,
        switch_times=[0.0, 3.0],
        true_a=[np.full(params.basis.m, 1.0), np.full(params.basis.m, 2.0)],
        meta={"scenario": "lab"},
    )
    trace.H[::10] = np.linspace(2.0, 1.0, len(trace.H[::10]))
    trace.save(tmp_path / "sim")
    assert main(["plot", str(tmp_path / "sim"), "--out", str(tmp_path / "p")]) == 0
    assert_not_blank(tmp_path / "p" / "fig4.png")
    assert main(["plot", str(tmp_path / "nothing"), "--out", str(tmp_path / "q")]) == 2


def test_figure_panels() -> None:
    params = parse_coverage(COVERAGE)
    kw = dict(region=params.region.vertices, means=params.basis.means, sigma2=params.basis.sigma2)
    states = synthetic_states(params.basis.m, 6.0)
    with_truth = RunTrace.from_states(
        states, switch_times=[0.0, 3.0], true_a=[np.ones(16), np.ones(16) * 2], **kw
    )
    fig = fig4_figure(with_truth)
    assert len(fig.axes) == 2
    titles = [ax.get_title() for ax in fig.axes]
    assert "(a)" in titles[0] and "(26)" in titles[0] and "(b)" in titles[1] and "(27)" in titles[1]
    switch_lines = [ln for ln in fig.axes[0].lines if ln.get_linestyle() == "--"]
    assert len(switch_lines) == 2  # both switching times marked
    assert fig.axes[1].get_xlabel() == "time [s]"
    assert len(estimate_figure(with_truth, "r3").axes) == 4  # estimate + truth, two colour bars
    assert len(estimate_figure(RunTrace.from_states(states, **kw)).axes) == 2  # no truth


def test_lowpass_is_zero_phase_and_removes_noise() -> None:
    fs = 10.0
    t = np.arange(0, 60, 1 / fs)
    clean = np.sin(2 * np.pi * 0.02 * t)
    noisy = clean + np.random.default_rng(0).normal(0, 0.3, len(t))
    noisy[100:110] = np.nan  # a gap stays a gap
    smooth = lowpass(noisy, fs, cutoff_hz=0.2)
    ok = np.isfinite(noisy)
    assert np.isnan(smooth[100:110]).all() and np.isfinite(smooth[ok]).all()
    raw_err = np.sqrt(np.mean((noisy[ok] - clean[ok]) ** 2))
    err = np.sqrt(np.mean((smooth[ok] - clean[ok]) ** 2))
    assert err < raw_err / 3
    step = (np.arange(600) >= 300).astype(float)  # a switch at sample 300
    crossing = int(np.argmax(lowpass(step, fs, cutoff_hz=0.2) >= 0.5))
    assert abs(crossing - 300) <= 1  # zero phase: the filtered curve does not lag the switch


@pytest.mark.parametrize("n", [1, 5])
def test_lowpass_on_short_series_does_not_fail(n: int) -> None:
    y = lowpass(np.arange(n, dtype=float), 10.0)
    assert y.shape == (n,) and (n < 2 or np.isfinite(y).all())


def test_samples_before_the_whole_fleet_reported_are_trimmed() -> None:
    params = parse_coverage(COVERAGE)
    kw = dict(region=params.region.vertices, means=params.basis.means, sigma2=params.basis.sigma2)
    states = synthetic_states(params.basis.m, 3.0)
    late = [(t + 0.25, m) if m.robot == "r4" else (t, m) for t, m in states]  # r4 heard later
    trace = RunTrace.from_states(late, **kw)
    assert np.isnan(trace.positions[0, 3]).all()
    T = len(trace.t)
    trimmed = trace.sliced(trace.first_full_sample(within_s=2.0))
    assert np.isfinite(trimmed.positions).all() and len(trimmed.t) == T - 3
    assert trimmed.a_hat.shape[0] == trimmed.rho_bar.shape[0] == T - 3
    assert trace.first_full_sample(within_s=0.1) == 0  # r4 came too late: nothing is cut


def test_truth_switches_move_onto_the_recording_clock() -> None:
    from adacov.runtime.truth import TrueDensity
    from adacov.tools.plots.command import shifted_switches

    params = parse_coverage(COVERAGE)
    truth = TrueDensity.from_config(TRUTH, params.basis)  # switches at 0 and 6 s after the epoch
    times, values = shifted_switches(truth, -2.0)  # recording began 2 s after the epoch
    assert times == [0.0, 4.0]
    assert np.array_equal(values[1], truth.a(6.0)) and np.array_equal(values[0], truth.a(0.0))
    times, values = shifted_switches(truth, -10.0)  # began after the last switch
    assert times == [0.0] and np.array_equal(values[0], truth.a(6.0))


def test_theta_is_drawn_unwrapped_and_the_data_stay() -> None:
    """Panel (b) of lyapunov.png: a bearing that turns steadily through the +-pi cut (wrapped as
    a restart from rest stores it) is drawn as the continuous angle; a gap stays a gap."""
    t = np.linspace(0.0, 10.0, 101)
    true = np.column_stack((0.5 * t, 3.0 - 0.6 * t))  # robot 0 passes pi, robot 1 passes -pi
    stored = np.angle(np.exp(1j * true))  # in (-pi, pi]: 2 pi steps at the cut
    stored[40, 0] = np.nan
    before = stored.copy()
    drawn = unwrapped(stored)
    assert np.array_equal(stored, before, equal_nan=True)  # the data are not changed
    assert np.isnan(drawn[40, 0]) and np.isfinite(np.delete(drawn[:, 0], 40)).all()
    ok = np.isfinite(drawn)
    assert np.allclose(drawn[ok], true[ok])
    assert np.nanmax(np.abs(np.diff(stored, axis=0))) > 6.0  # there was a jump to remove
