"""What the browser tests share: Debian's Chromium, its headless flags, and a polling wait."""

from __future__ import annotations

import time
from pathlib import Path

CHROMIUM = Path("/usr/bin/chromium")  # Debian's package (.ci/system-deps.sh installs it)
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--no-first-run"]


def wait_for(cond, timeout: float = 30.0, what: str = "condition"):
    """Poll ``cond`` every 50 ms until it returns something truthy; fail after ``timeout`` s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = cond()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")
