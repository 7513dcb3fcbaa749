"""Import layering, checked in a fresh interpreter: the pure core imports only numpy/scipy, the
wire messages do not import the core, the drivers import nothing of the runtime or the tools."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def modules_after_import(module: str) -> set[str]:
    """Every module a fresh interpreter holds after ``import module`` (nothing else imported)."""
    code = f"import json, sys; import {module}; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(json.loads(out.stdout))


def adacov_modules(loaded: set[str]) -> set[str]:
    return {m for m in loaded if m == "adacov" or m.startswith("adacov.")}


def test_the_core_imports_nothing_but_numpy_scipy_and_itself() -> None:
    loaded = modules_after_import("adacov.runtime.coverage")
    for banned in ("yaml", "zenoh", "serial", "shapely", "rich", "adacov.drivers"):
        assert not any(m == banned or m.startswith(banned + ".") for m in loaded), banned
    assert "adacov.runtime.config" not in loaded and "adacov.runtime.coverage_config" not in loaded
    ours = adacov_modules(loaded) - {"adacov", "adacov.runtime"}
    assert ours and all(
        m.startswith("adacov.runtime.coverage.") or m == "adacov.runtime.coverage" for m in ours
    ), ours
    assert "numpy" in loaded and "scipy.linalg" in loaded  # the check sees real imports


def test_the_wire_messages_do_not_import_the_core() -> None:
    loaded = modules_after_import("adacov.runtime.messages")
    assert not any(m.startswith("adacov.runtime.coverage") for m in loaded)


@pytest.mark.parametrize(
    "module", ["adacov.drivers.loopback", "adacov.drivers.arcos", "adacov.drivers.phidgets"]
)
def test_drivers_import_nothing_of_the_runtime_or_tools(module: str) -> None:
    ours = adacov_modules(modules_after_import(module))
    assert not any(m.startswith(("adacov.runtime", "adacov.tools")) for m in ours), ours
