"""``adacov daemon --check`` as a real process on the issue's bad files: exit 2 and one line."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from adacov.runtime.config import CONFIG_DIR
from adacov.tools.demo.fleet import adacov_cmd

pytestmark = pytest.mark.integration
P3AT = (CONFIG_DIR / "robots" / "p3at-1.yaml").read_text()


def bad_files(tmp: Path) -> dict[str, tuple[bytes, str]]:
    """name -> (file content, the key path the one line must name)."""
    (tmp / "broken.json5").write_text('{ mode: "peer", listen: { endpoints: [ }\n')
    return {
        "binary": (b"\x7fELF\x02\x01\x01\x00" + bytes(range(256)), "binary.yaml"),
        "latin1": (P3AT.replace("id: p3at-1", "id: caf\xe9").encode("latin-1"), "latin1.yaml"),
        "deep": (b"a: " + b"[" * 3000 + b"]" * 3000, "deep.yaml"),
        "grid": (P3AT.replace("[8, 8]", "[100000, 100000]").encode(), "coverage.basis.grid[0]"),
        "dup": (
            P3AT.replace("  channel: 0", "  channel: 0\n  channel: 1").encode(),
            "light.channel",
        ),
        "json5": (
            P3AT.replace("robot.json5", str(tmp / "broken.json5")).encode(),
            "bus.zenoh_config",
        ),
        "syntax": (P3AT.replace("  dt: 0.1", "  dt: [0.1").encode(), "syntax.yaml"),
    }


def test_bad_files_are_one_line_and_exit_2(tmp_path: Path) -> None:
    for name, (content, path) in bad_files(tmp_path).items():
        config = tmp_path / f"{name}.yaml"
        config.write_bytes(content)
        proc = subprocess.run(
            adacov_cmd("daemon", "--check", "--config", str(config)),
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert proc.returncode == 2, (name, proc.stderr)
        lines = proc.stderr.splitlines()
        assert len(lines) == 1 and "Traceback" not in proc.stderr, (name, proc.stderr)
        assert lines[0].startswith("config error: ") and path in lines[0].split(": ")[1], lines
