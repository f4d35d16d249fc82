"""Waiting for what a stream or a thread will do: a loaded machine is late, never wrong."""

from __future__ import annotations

import time


def until(condition, timeout: float = 5.0) -> bool:
    """True once condition() holds; False if it has not within `timeout` seconds."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True
