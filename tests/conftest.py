"""Root of the test suite: unit/ (pure, in-process), integration/ (real processes, zenoh sessions
on 127.0.0.1, pseudo-terminals), hardware/ (a real robot named in the environment).

Every test under integration/ carries the ``integration`` mark and every test under hardware/ the
``hardware`` mark, whatever its module says, so ``pytest -m "not integration"`` is the fast loop.
Shared helpers live in tests/helpers/ (``from helpers.fakes import ...``).
"""

from __future__ import annotations

from pathlib import Path

import pytest

HERE = Path(__file__).parent


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        parts = Path(str(item.fspath)).relative_to(HERE).parts
        if parts and parts[0] in ("integration", "hardware"):
            item.add_marker(getattr(pytest.mark, parts[0]))
