"""The systemd template unit: ``systemd-analyze verify`` prints nothing, the hardening scores well.

Only offline analysis: systemd is never booted or contacted (docs/operations.md, systemd).
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from adacov.runtime.config import CONFIG_DIR

UNIT = CONFIG_DIR / "systemd" / "adacov@.service"
ANALYZE = shutil.which("systemd-analyze")
needs_analyze = pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze is not installed")

#: docs/operations.md (systemd), to the letter
HARDENING = {
    "DynamicUser": ["yes"],
    "SupplementaryGroups": ["dialout"],
    "DevicePolicy": ["closed"],
    "DeviceAllow": ["char-ttyUSB rw", "char-ttyS rw", "char-usb_device rw"],
    "ProtectSystem": ["strict"],
    "RestrictAddressFamilies": ["AF_UNIX AF_INET AF_INET6 AF_NETLINK"],
}


def service_section() -> dict[str, list[str]]:
    values: dict[str, list[str]] = {}
    section = ""
    for line in UNIT.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("["):
            section = line.strip("[]")
            continue
        key, _, value = line.partition("=")
        if section == "Service":
            values.setdefault(key, []).append(value)
    return values


def test_unit_has_the_design_hardening_and_notify_settings() -> None:
    svc = service_section()
    for key, expected in HARDENING.items():
        assert svc.get(key) == expected, key
    assert svc["StateDirectory"] and svc["StateDirectory"][0]
    assert "PrivateDevices" not in svc  # it would hide /dev/ttyUSB0
    assert svc["Type"] == ["notify"] and svc["NotifyAccess"] == ["main"]
    assert svc["Restart"] == ["on-failure"] and svc["WatchdogSec"]
    assert "%i" in svc["ExecStart"][0] and "adacov daemon --config" in svc["ExecStart"][0]


def verify(unit_dir: Path, instance: str = "adacov@p3at-1.service") -> str:
    assert ANALYZE is not None
    proc = subprocess.run(
        [ANALYZE, "verify", str(unit_dir / instance)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=unit_dir,
    )
    return (proc.stdout + proc.stderr).strip()


@needs_analyze
def test_verify_prints_nothing(tmp_path: Path) -> None:
    shutil.copy(UNIT, tmp_path / UNIT.name)
    assert verify(tmp_path) == ""


@needs_analyze
def test_verify_does_complain_about_a_broken_unit(tmp_path: Path) -> None:
    # the oracle itself: a misspelt key and a missing binary are reported as output
    text = UNIT.read_text().replace("WatchdogSec=", "WatchdogSecs=")
    text = text.replace("ExecStart=/usr/bin/env", "ExecStart=/nonexistent/adacov-bin")
    (tmp_path / UNIT.name).write_text(text)
    out = verify(tmp_path)
    assert "WatchdogSecs" in out
    assert "/nonexistent/adacov-bin is not executable" in out


@needs_analyze
def test_security_exposure_below_threshold(tmp_path: Path) -> None:
    shutil.copy(UNIT, tmp_path / UNIT.name)
    assert ANALYZE is not None
    # the threshold is the exposure level times ten: 30 means "3.0 OK" or better
    proc = subprocess.run(
        [ANALYZE, "security", "--offline=true", "--threshold=30", "adacov@p3at-1.service"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr
    assert "Overall exposure level" in proc.stdout
