"""Hardware tests: they run only when a real device is named in the environment.

ADACOV_ARCOS_PORT=/dev/ttyUSB0 (any pyserial URL) reruns the portable ARCOS client tests against
that robot; ADACOV_ARCOS_MOTION=1 is needed as well for the tests that make the wheels turn.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import pytest

ARCOS_PORT_ENV = "ADACOV_ARCOS_PORT"
ARCOS_MOTION_ENV = "ADACOV_ARCOS_MOTION"


@dataclass
class RealTarget:
    """What the portable client tests need: the URL, and no emulator to look inside."""

    url: str
    server: None = None


@pytest.fixture
def arcos_target() -> RealTarget:
    port = os.environ.get(ARCOS_PORT_ENV)
    if not port:
        pytest.skip(f"set {ARCOS_PORT_ENV} to a robot's pyserial URL to run hardware tests")
    return RealTarget(port)
