"""Whether a child process has gone (for the tests that kill a parent and check its workers)."""

from __future__ import annotations

import time


def gone(pid: int) -> bool:
    """The process has exited (no such process, or a zombie nobody reaped yet)."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except FileNotFoundError:
        return True


def wait_gone(pid: int, timeout_s: float = 30.0) -> bool:
    """Poll :func:`gone` until it holds or ``timeout_s`` [s] passed; its last answer."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if gone(pid):
            return True
        time.sleep(0.05)
    return gone(pid)
