"""The daemon's config schema: shipped files load, fleet files merge, every error names its key."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from adacov.runtime.assembly import build_drivers
from adacov.runtime.config import CONFIG_DIR, ConfigError, load_yaml
from adacov.runtime.daemon_config import DaemonOptions, deep_merge, load_daemon_config
from adacov.runtime.zenoh_config import BusSettings

ROBOTS = CONFIG_DIR / "robots"
LAB_POSES = [(0.6, 0.6, 0.0), (1.6, 0.6, 0.0), (0.6, 1.6, 0.0), (1.6, 1.6, 0.0)]


def write(tmp_path: Path, data: dict[str, Any]) -> Path:
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def loopback_one(**changes: Any) -> dict[str, Any]:
    """loop-1 of the shipped loopback fleet as a single-robot file, with changes on top."""
    raw = load_yaml(ROBOTS / "loopback.yaml")
    robots = raw.pop("robots")
    data = deep_merge(raw, robots["loop-1"])
    data["robot"] = {"id": "loop-1"}
    return deep_merge(data, changes)


@pytest.mark.parametrize("i", [1, 2, 3, 4])
def test_lab_robot_files(i: int) -> None:
    cfg = load_daemon_config(ROBOTS / f"p3at-{i}.yaml")
    assert cfg.robot_id == f"p3at-{i}" and cfg.fleet == "lab"
    assert cfg.odom_origin == LAB_POSES[i - 1]
    assert cfg.base_cls.__name__ == "ArcosBase" and cfg.base_kwargs["port"] == "/dev/ttyUSB0"
    assert cfg.light_cls.__name__ == "PhidgetsLight" and cfg.light_kwargs["model"] == "1127"
    assert cfg.params.region.area == pytest.approx(4.7 * 6.6)
    assert cfg.params.basis.m == 64 and cfg.params.basis.sigma2 == pytest.approx(0.7)
    assert cfg.params.xi == 1000.0 and cfg.params.zeta == 1.0 and cfg.params.beta == 0.1
    assert cfg.bus.mode == "peer" and not cfg.bus.multicast_scouting and cfg.bus.connect
    assert cfg.bus.zenoh_config == CONFIG_DIR / "zenoh" / "robot.json5"
    assert cfg.options.autostart is False and cfg.truth is None


def test_loopback_fleet_matches_the_lab() -> None:
    lab = load_daemon_config(ROBOTS / "p3at-1.yaml").params.fingerprint()
    for i in range(1, 5):
        cfg = load_daemon_config(ROBOTS / "loopback.yaml", f"loop-{i}")
        assert cfg.robot_id == f"loop-{i}"
        # the same coverage config as the real fleet: same fingerprint
        assert cfg.params.fingerprint() == lab
        assert tuple(cfg.base_kwargs["start_pose"]) == LAB_POSES[i - 1]
        assert cfg.loopback_light and cfg.truth is not None
        assert cfg.bus.listen == (f"tls/127.0.0.1:{7450 + i}",)
        sec = cfg.bus.security  # secure by default: its own certificate, the fleet as roster
        assert sec is not None and sec.cert == ROBOTS / "certs" / f"loop-{i}.pem"
        assert sec.robots == ("loop-1", "loop-2", "loop-3", "loop-4")


@pytest.mark.parametrize(("robot", "path"), [(None, "robots"), ("loop-9", "robots.loop-9")])
def test_fleet_file_needs_a_known_robot(robot: str | None, path: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_daemon_config(ROBOTS / "loopback.yaml", robot)
    assert err.value.path == path and "loop-1" in str(err.value)


@pytest.mark.parametrize(
    ("changes", "path", "text"),
    [
        ({"daemn": {}}, "daemn", "did you mean 'daemon'"),
        ({"daemon": {"stale_after_s": -1}}, "daemon.stale_after_s", "> 0"),
        ({"daemon": {"autostart": "yes"}}, "daemon.autostart", "true or false"),
        ({"daemon": {"odom_max_ag_s": 1}}, "daemon.odom_max_ag_s", "odom_max_age_s"),
        ({"bus": {"listen": ["127.0.0.1:7447"]}}, "bus.listen[0]", "not an endpoint"),
        ({"bus": {"mode": "client", "connect": []}}, "bus.connect", "client"),
        ({"bus": {"zenoh_config": "nope.json5"}}, "bus.zenoh_config", "no such file"),
        ({"base": {"v_max_m_s": -1.0}}, "base.v_max_m_s", "(0, 10]"),
        ({"base": {"v_max_m_s": 1e9}}, "base.v_max_m_s", "(0, 10]"),
        ({"base": {"start_pose": [0, 0, 1e9]}}, "base.start_pose[2]", "12.57"),
        ({"base": {"seed": 0.5}}, "base.seed", "integer"),
        ({"daemon": {"stale_after_s": 1e9}}, "daemon.stale_after_s", "<= 60"),
        ({"daemon": {"fault_exit_s": 1e9}}, "daemon.fault_exit_s", "<= 3600"),
        ({"robot": {"lux_per_unit": 1e300}}, "robot.lux_per_unit", "<= 1e+06"),
        ({"robot": {"odom_origin": [0, 0, 1e9]}}, "robot.odom_origin[2]", "<="),
        ({"bus": {"lease_ms": 10**9}}, "bus.lease_ms", "<= 600000"),
        ({"bus": {"connect": ["tcp/127.0.0.1:99999"]}}, "bus.connect[0]", "65535"),
        ({"bus": {"zenoh_config": "/etc/passwd"}}, "bus.zenoh_config", "not a valid zenoh"),
        ({"bus": {"security": None}}, "bus.security", "insecure: true"),
        ({"bus": {"security": {"dir": "c", "insecur": True}}}, "bus.security.insecur", "mean"),
        ({"bus": {"security": {"robots": "loop-1"}}}, "bus.security.robots", "list of ids"),
        ({"bus": {"security": {"dir": None}}}, "bus.security.ca", "missing"),
        ({"bus": {"listen": ["tcp/127.0.0.1:7451"]}}, "bus.listen[0]", "tls/127.0.0.1:7451"),
        ({"bus": {"security": {"insecure": True}}}, "bus.listen[0]", "needs bus.security"),
        ({"base": {"v_max": 1.0}}, "base.v_max", "did you mean"),
        ({"robot": {"odom_origin": [0, 0]}}, "robot.odom_origin", "heading"),
        ({"robot": {"id": "bad id"}}, "robot.id", "A-Za-z"),
        ({"fleet": "a/b"}, "fleet", "A-Za-z"),
        ({"coverage": {"dt": 0}}, "coverage.dt", ""),
        ({"truth": {"kind": "nope"}}, "truth.kind", "light_sources"),
        ({"daemon": {"phase_ms": 100.0}}, "daemon.phase_ms", "[0, 100)"),
        ({"daemon": {"phase_ms": "early"}}, "daemon.phase_ms", "number or null"),
        ({"daemon": {"peer_hold_s": 2.0}}, "daemon.peer_hold_s", ">= stale_after_s (5)"),
        ({"daemon": {"peer_hold_s": 0}}, "daemon.peer_hold_s", "> 0"),
    ],
)
def test_errors_name_the_key(tmp_path: Path, changes: dict[str, Any], path: str, text: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_daemon_config(write(tmp_path, loopback_one(**changes)))
    assert err.value.path == path
    assert text in str(err.value)


def test_truth_required_for_loopback_light_and_refused_for_a_real_one(tmp_path: Path) -> None:
    data = loopback_one()
    del data["truth"]
    with pytest.raises(ConfigError) as err:
        load_daemon_config(write(tmp_path, data))
    assert err.value.path == "truth"
    lab = load_yaml(ROBOTS / "p3at-1.yaml")
    lab["truth"] = loopback_one()["truth"]
    with pytest.raises(ConfigError) as err:
        load_daemon_config(write(tmp_path, lab))
    assert err.value.path == "truth"


def test_a_simulated_light_over_an_arcos_base(tmp_path: Path) -> None:
    """The pairing the daemon will build is built at validation: loopback light over arcos is
    refused naming the key and the fix; the field light over arcos validates and samples."""
    arcos = {"driver": "arcos", "port": "socket://127.0.0.1:1"}
    data = loopback_one(base=None)
    data["base"] = arcos
    with pytest.raises(ConfigError) as err:
        load_daemon_config(write(tmp_path, data))
    assert err.value.path == "light" and "driver: field" in str(err.value)
    data["light"] = {"driver": "field", "noise_std_rel": 0.02}
    data["robot"]["odom_origin"] = [0.6, 0.6, 0.0]
    cfg = load_daemon_config(write(tmp_path, data))
    base, light = build_drivers(cfg, epoch=0.0)
    assert type(base).__name__ == "ArcosBase" and type(light).__name__ == "FieldLight"
    assert light.odom_origin == (0.6, 0.6, 0.0)  # type: ignore[attr-defined]
    data["light"] = {"driver": "field", "noise_std_lux": -1.0}
    with pytest.raises(ConfigError) as err:
        load_daemon_config(write(tmp_path, data))
    assert err.value.path == "light.noise_std_lux" and "[0, 1e+06]" in str(err.value)


def test_daemon_check_refuses_a_pairing_that_cannot_run(tmp_path: Path) -> None:
    data = loopback_one()
    data["base"] = {"driver": "arcos", "port": "socket://127.0.0.1:1"}
    cmd = [sys.executable, "-m", "adacov.tools.cli", "daemon", "--check", "--config"]
    out = subprocess.run([*cmd, str(write(tmp_path, data))], capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stderr.startswith("config error: light: the loopback light reads")


def test_robot_override_and_defaults(tmp_path: Path) -> None:
    data = loopback_one()
    del data["daemon"]
    cfg = load_daemon_config(write(tmp_path, data), "other-7")
    assert cfg.robot_id == "other-7"
    assert cfg.options == DaemonOptions()
    assert cfg.options.stale_after_s == 5.0 and not cfg.options.autostart
    assert cfg.lux_per_unit == 1.0 and cfg.odom_origin == (0.0, 0.0, 0.0)


def test_deep_merge_nested_and_replacing() -> None:
    base = {"a": {"b": 1, "c": [1, 2]}, "d": 1}
    out = deep_merge(base, {"a": {"c": [3], "e": 2}})
    assert out == {"a": {"b": 1, "c": [3], "e": 2}, "d": 1}
    assert base == {"a": {"b": 1, "c": [1, 2]}, "d": 1}  # not modified


def test_bus_settings_json_values() -> None:
    s = BusSettings.from_config({"listen": "tcp/127.0.0.1:7001", "lease_ms": 1500})
    values = s.zenoh_config_json()
    assert values["mode"] == '"peer"' and values["scouting/multicast/enabled"] == "false"
    assert values["listen/endpoints"] == '["tcp/127.0.0.1:7001"]'
    assert values["transport/link/tx/lease"] == "1500" and "connect/endpoints" not in values


def test_fleet_file_slots_spread_the_robots_over_the_period(tmp_path: Path) -> None:
    phases = [
        load_daemon_config(ROBOTS / "loopback.yaml", f"loop-{i}").options.phase_ms
        for i in (1, 2, 3, 4)
    ]
    assert phases == [0.0, 25.0, 50.0, 75.0]  # 4 robots, dt = 0.1 s
    assert load_daemon_config(write(tmp_path, loopback_one())).options.phase_ms is None
    explicit = loopback_one(daemon={"phase_ms": 12.5})
    assert load_daemon_config(write(tmp_path, explicit)).options.phase_ms == 12.5
    raw = load_yaml(ROBOTS / "loopback.yaml")
    raw["daemon"]["phase_ms"] = None  # a fleet file may turn the slots off
    fleet = tmp_path / "fleet.yaml"
    fleet.write_text(yaml.safe_dump(raw))
    assert load_daemon_config(fleet, "loop-3").options.phase_ms is None


def test_fleet_start_poses_closer_than_two_radii_are_refused(tmp_path: Path) -> None:
    raw = load_yaml(ROBOTS / "loopback.yaml")
    raw["robots"]["loop-3"]["base"]["start_pose"] = [2.2, 1.0, 0.0]  # 0.72 m from loop-2
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError) as err:
        load_daemon_config(path, "loop-1")
    assert err.value.path == "robots.loop-3.base.start_pose"
    assert "0.72 m from robots.loop-2.base.start_pose" in str(err.value)
    raw["robot"] = {"radius_m": 0.3}  # smaller robots fit: 0.72 >= 0.6
    path.write_text(yaml.safe_dump(raw))
    assert load_daemon_config(path, "loop-1").radius_m == 0.3


def test_spacing_composes_odom_origin_with_the_start_pose(tmp_path: Path) -> None:
    raw = load_yaml(ROBOTS / "loopback.yaml")
    # loop-2's odometry frame turned by 90 deg at (0.6, 0.6): start_pose (1, 0) lands on (0.6, 1.6),
    # where loop-3 starts
    raw["robots"]["loop-2"]["robot"] = {"odom_origin": [0.6, 0.6, math.pi / 2]}
    raw["robots"]["loop-2"]["base"]["start_pose"] = [1.0, 0.0, 0.0]
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError) as err:
        load_daemon_config(path, "loop-1")
    assert err.value.path == "robots.loop-3.base.start_pose" and "0.00 m from" in str(err.value)


@pytest.mark.parametrize(
    ("safety", "key", "text"),
    [
        ({"separation_safe_m": 0.7}, "safety.separation_safe_m", ">= 0.82"),
        ({"separation_slow_m": 0.9}, "safety.separation_slow_m", "> 0.9"),
        ({"sonar_stop_m": 0.5, "sonar_slow_m": 0.4}, "safety.sonar_slow_m", "> 0.5"),
        ({"sonar_cone_rad": 4.0}, "safety.sonar_cone_rad", "<="),
        ({"backoff_v_m_s": 0.0}, "safety.backoff_v_m_s", "> 0"),
        ({"enabled": "yes"}, "safety.enabled", "true, false or null"),
        ({"sonar_stop": 0.3}, "safety.sonar_stop", "did you mean 'sonar_stop_m'"),
    ],
)
def test_bad_safety_values_name_their_key(
    tmp_path: Path, safety: dict, key: str, text: str
) -> None:
    data = load_yaml(ROBOTS / "p3at-1.yaml")
    data["safety"] = safety
    with pytest.raises(ConfigError) as err:
        load_daemon_config(write(tmp_path, data))
    assert err.value.path == key and text in str(err.value)


def test_safety_is_on_for_the_lab_robots_and_off_for_loopback() -> None:
    assert load_daemon_config(ROBOTS / "p3at-1.yaml").safety is not None
    assert load_daemon_config(ROBOTS / "loopback.yaml", "loop-1").safety is None
