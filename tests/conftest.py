"""Suite-wide settings: per-test time limits that catch hangs, not slowness."""

from __future__ import annotations

import pytest

from tests.support import SUBPROCESS_TIMEOUT

#: a slow end-to-end test may run several child processes one after another
SLOW_TEST_TIMEOUT = 4 * SUBPROCESS_TIMEOUT


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("slow") and not item.get_closest_marker("timeout"):
            item.add_marker(pytest.mark.timeout(SLOW_TEST_TIMEOUT))
