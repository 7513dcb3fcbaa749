"""The portable ARCOS client tests (tests/integration/test_arcos_client.py PORTABLE) against a
real P3-AT.

Skipped unless ADACOV_ARCOS_PORT names the robot's port; the tests that drive need
ADACOV_ARCOS_MOTION=1 too (give the robot 1 m of free floor ahead and let it turn on the spot).
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest

ARCOS_PORT_ENV = "ADACOV_ARCOS_PORT"  # the same names as in conftest.py
ARCOS_MOTION_ENV = "ADACOV_ARCOS_MOTION"

pytestmark = [
    pytest.mark.hardware,
    pytest.mark.skipif(not os.environ.get(ARCOS_PORT_ENV), reason=f"{ARCOS_PORT_ENV} not set"),
]

_SUITE = Path(__file__).resolve().parents[1] / "integration" / "test_arcos_client.py"
_spec = importlib.util.spec_from_file_location("arcos_client_suite", _SUITE)
assert _spec is not None and _spec.loader is not None
_suite = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = _suite  # dataclasses look their module up there
_spec.loader.exec_module(_suite)

_needs_motion = pytest.mark.skipif(
    os.environ.get(ARCOS_MOTION_ENV) != "1",
    reason=f"{ARCOS_MOTION_ENV}=1 not set: wheels stay still",
)
_STILL = {"test_handshake"}  # tests that never command motion

for _name in _suite.PORTABLE:
    _test = getattr(_suite, _name)
    globals()[_name] = _test if _name in _STILL else _needs_motion(_test)
