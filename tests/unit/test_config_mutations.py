"""Mutated shipped configs through ``adacov daemon --check``: exit 0, or exit 2 with exactly one
line ``config error: <key path>: ...`` on stderr; never a traceback, never several lines.

The mutations are the ones of issue 12's 300-file experiment: byte flips, deletions, swapped
values, deep nesting, huge and non-finite numbers, values of the wrong type, repeated lines.
"""

from __future__ import annotations

import contextlib
import re
import tempfile
import warnings
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from adacov.runtime.config import CONFIG_DIR
from adacov.runtime.yaml_strict import MAX_ALIASES
from adacov.tools.cli import main

SEEDS = sorted((CONFIG_DIR / "robots").glob("*.yaml")) + sorted(
    (CONFIG_DIR / "scenarios").glob("*.yaml")
)
#: a YAML scalar value after ``key: `` or in a flow list/mapping
VALUE = re.compile(rb"(?<=[:\[,] )[^\s,\[\]{}#]+")
#: a flow list or mapping after ``key: `` to the end of its line (a section, a pose, a list)
FLOW = re.compile(rb"(?<=: )[\[{][^\n#]*")
HUGE = [b"1e308", b"1.0e309", b"-1.0e308", b"9" * 400, b".nan", b".inf", b"-.inf", b"1.0e-300"]
HUGE += [b"0", b"-0.0", b"100000", b"-9600", b"4294967296"]
WRONG = [b"[]", b"{}", b"null", b"true", b"'text'", b"[1, 2]", b"{a: 1}", b"!!binary AAAA"]
WRONG += [b"2001-01-01", b"/etc/passwd", b"&a 1", b"*a", b"~", b"'\xc3\xa9'"]
ERROR_LINE = re.compile(r"^config error: (?P<path>\S.*?): (?P<what>\S.*)$")


def _values(text: bytes) -> list[re.Match[bytes]]:
    return list(VALUE.finditer(text))


def alias_chain(leaf: bytes, levels: int, fan: int) -> bytes:
    """A flow list whose item k is ``fan`` aliases of item k-1: ``fan**levels`` leaves from
    ``levels * fan`` aliases (the "billion laughs" in one value)."""
    items = [b"&x0 " + leaf]
    for k in range(1, levels + 1):
        items.append(b"&x%d [" % k + b", ".join([b"*x%d" % (k - 1)] * fan) + b"]")
    return b"[" + b", ".join(items) + b"]"


@st.composite
def mutation(draw: st.DrawFn, text: bytes) -> bytes:
    kinds = ["flip", "delete", "swap", "nest", "huge", "wrong", "repeat", "flow", "alias"]
    kind = draw(st.sampled_from(kinds))
    values = _values(text)
    flows = list(FLOW.finditer(text))
    if kind == "flow" and flows:  # a whole section or pose replaced by a wrong value
        f = flows[draw(st.integers(0, len(flows) - 1))]
        return text[: f.start()] + draw(st.sampled_from(WRONG + HUGE)) + text[f.end() :]
    if kind == "flip":
        i = draw(st.integers(0, len(text) - 1))
        return text[:i] + bytes([draw(st.integers(0, 255))]) + text[i + 1 :]
    if kind == "delete":
        i = draw(st.integers(0, len(text) - 1))
        return text[:i] + text[i + draw(st.integers(1, 200)) :]
    if kind == "repeat":
        lines = text.splitlines(keepends=True)
        i = draw(st.integers(0, len(lines) - 1))
        j = draw(st.integers(0, len(lines)))
        return b"".join(lines[:j] + [lines[i]] + lines[j:])
    a = values[draw(st.integers(0, len(values) - 1))]
    if kind == "swap":
        b = values[draw(st.integers(0, len(values) - 1))]
        first, second = sorted((a, b), key=lambda m: m.start())
        if first.end() > second.start():
            return text
        return (
            text[: first.start()]
            + second.group()
            + text[first.end() : second.start()]
            + first.group()
            + text[second.end() :]
        )
    if kind == "nest":
        depth = draw(st.integers(1, 2000))
        new = b"[" * depth + a.group() + b"]" * depth
    elif kind == "alias":
        new = alias_chain(a.group(), draw(st.integers(1, 60)), draw(st.integers(1, 9)))
    else:
        new = draw(st.sampled_from(HUGE if kind == "huge" else WRONG))
    return text[: a.start()] + new + text[a.end() :]


@st.composite
def mutated_config(draw: st.DrawFn) -> tuple[str, bytes]:
    seed = draw(st.sampled_from(SEEDS))
    text = seed.read_bytes()
    for _ in range(draw(st.integers(1, 3))):
        if len(text) < 2 or not _values(text):
            break
        text = draw(mutation(text))
    return seed.name, text


def check_in_process(path: Path, robot: str | None) -> tuple[int, str]:
    argv = ["daemon", "--check", "--config", str(path)] + (["--robot", robot] if robot else [])
    # real files: the daemon enables faulthandler on stderr, which needs a file descriptor
    with tempfile.TemporaryFile("w+") as err, tempfile.TemporaryFile("w+") as out:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            code = main(argv)
        err.seek(0)
        return code, err.read()


def assert_one_line_or_ok(code: int, stderr: str) -> None:
    assert "Traceback" not in stderr, stderr
    lines = [ln for ln in stderr.splitlines() if not ln.startswith("warning: ")]
    if code == 0:
        assert not lines, stderr
        return
    assert code == 2, (code, stderr)
    assert len(lines) == 1 and ERROR_LINE.match(lines[0]), stderr


@settings(
    max_examples=250,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(mutated_config())
def test_mutated_configs_check_cleanly(case: tuple[str, bytes]) -> None:
    name, text = case
    robot = "loop-2" if name == "loopback.yaml" else None
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / name
        path.write_bytes(text)
        code, stderr = check_in_process(path, robot)
    assert_one_line_or_ok(code, stderr)


def test_unmutated_robot_configs_pass() -> None:
    """The oracle's other side: the shipped robot files themselves check cleanly."""
    for seed in SEEDS[:5]:
        robot = "loop-2" if seed.name == "loopback.yaml" else None
        assert check_in_process(seed, robot) == (0, ""), seed


LOOPBACK = CONFIG_DIR / "robots" / "loopback.yaml"
P3AT = CONFIG_DIR / "robots" / "p3at-1.yaml"
LOOP3_BASE = "    base: {start_pose: [0.6, 1.6, 0.0]}"


@pytest.mark.parametrize(
    ("seed", "old", "new", "path"),
    [
        (LOOPBACK, LOOP3_BASE, "    base: [1, 2]", None),  # another robot's overrides
        (LOOPBACK, LOOP3_BASE, "    base: {start_pose: [" + "9" * 400 + ", 1, 0]}", None),
        (LOOPBACK, LOOP3_BASE, "    base: {start_pose: [.inf, 1, .nan]}", None),
        (LOOPBACK, LOOP3_BASE, LOOP3_BASE + "\n    robot: [1]", "robots.loop-3.robot"),
        (LOOPBACK, "  loop-3:\n", "  loop-3: [1]\n  loop-5:\n", "robots.loop-3"),
        (P3AT, "grid: [8, 8]", "grid: [100000, 100000]", "coverage.basis.grid[0]"),
        (P3AT, "baudrate: 9600", "baudrate: -9600", "base.baudrate"),
        (P3AT, "port: /dev/ttyUSB0", "port: 5", "base.port"),
        (P3AT, "zenoh_config: robot.json5", "zenoh_config: /etc/passwd", "bus.zenoh_config"),
        (P3AT, "sigma2: 0.7", "sigma2: 1.0e-300", "coverage.basis.sigma2"),
        (P3AT, "sigma2: 0.7", "sigma2: 1.0e+300", "coverage.basis.sigma2"),
        (P3AT, "beta: 0.1", "beta: 1.0e+308", "coverage.estimator.beta"),
        (P3AT, "v_m_s: 0.4", "v_m_s: 1.0e+9", "coverage.limits.v_m_s"),
        (P3AT, "rho_min: null", "rho_min: 1.0e+9", "coverage.steering.rho_min"),
        (P3AT, "  lease_ms: 10000", "  lease_ms: 10000\n  lease_ms: 1", "bus.lease_ms"),
        (P3AT, "fleet: lab", "fleet: lab\x01", None),
    ],
)
def test_known_bad_configs(
    tmp_path: Path, seed: Path, old: str, new: str, path: str | None
) -> None:
    """The issue's configs that passed or crashed, and the ones this test's search found."""
    text = seed.read_text()
    assert old in text
    config = tmp_path / seed.name
    config.write_text(text.replace(old, new, 1))
    robot = "loop-2" if seed == LOOPBACK else None
    code, stderr = check_in_process(config, robot)
    assert_one_line_or_ok(code, stderr)
    if path is not None:
        assert code == 2 and stderr.startswith(f"config error: {path}: "), stderr


@pytest.mark.parametrize(
    ("levels", "fan", "words"),
    [(7, 9, "aliases expand to more than"), (40, 2, f"more than {MAX_ALIASES} aliases")],
)
def test_alias_bombs_are_one_config_error_line(
    tmp_path: Path, levels: int, fan: int, words: str
) -> None:
    """9**7 leaves from 63 aliases (refused by the expansion), 2**40 from 80 (by the count)."""
    config = tmp_path / P3AT.name
    bomb = alias_chain(b"0.7", levels, fan).decode()
    config.write_text(P3AT.read_text().replace("sigma2: 0.7", "sigma2: " + bomb, 1))
    code, stderr = check_in_process(config, None)
    assert_one_line_or_ok(code, stderr)
    assert code == 2 and words in stderr, stderr


SCENARIOS = sorted((CONFIG_DIR / "scenarios").glob("*.yaml"))


@st.composite
def mutated_scenario(draw: st.DrawFn) -> bytes:
    text = draw(st.sampled_from(SCENARIOS)).read_bytes()
    for _ in range(draw(st.integers(1, 3))):
        if len(text) < 2 or not _values(text):
            break
        text = draw(mutation(text))
    return text


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_scenario())
def test_mutated_scenarios_load_or_name_the_key(text: bytes) -> None:
    """``adacov sim``'s loader: a scenario loads, or fails with one ConfigError line."""
    from adacov.runtime.config import ConfigError
    from adacov.tools.sim.scenario import load_scenario

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "mutated.yaml"
        path.write_bytes(text)
        try:
            with warnings.catch_warnings():  # a mutated zeta may warn of its consensus gain
                warnings.simplefilter("ignore", RuntimeWarning)
                scenario = load_scenario(str(path))
        except ConfigError as exc:
            assert "\n" not in str(exc) and ERROR_LINE.match(f"config error: {exc}"), str(exc)
            return
        assert len(scenario.start_poses(0)) >= 1
