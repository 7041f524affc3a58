"""Waiting on the studio's own threads (the replay and the renderer) from a test."""

from __future__ import annotations

import time


def wait_until(predicate, timeout: float = 30.0, what: str = "condition"):
    """Poll until predicate() is truthy and return its value; fail naming `what` after `timeout` s.

    Browser pages are waited on with page.wait_for_timeout instead; this polls the server side.
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")
