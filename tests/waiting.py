"""Waiting for a condition in a test (importable from every test: pytest's `pythonpath`)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import pytest


def wait_for(predicate: Callable[[], Any], timeout: float, what: str, *, poll: float = 0.05) -> Any:
    """The first true value of `predicate()`, polled every `poll` s; the test fails after
    `timeout` s saying what it waited for."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(poll)
    pytest.fail(f'timed out after {timeout:g} s waiting for {what}')
