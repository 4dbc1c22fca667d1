"""Progress lines on stderr for long runs: elapsed time, the time left at most, a label."""

from __future__ import annotations

import math
import sys
import time
from typing import Any


def clock(seconds: float) -> str:
    """Seconds as h:mm:ss or m:ss."""
    s = max(0, int(round(seconds)))
    h, rem = divmod(s, 3600)
    return f"{h}:{rem // 60:02d}:{rem % 60:02d}" if h else f"{rem // 60}:{rem % 60:02d}"


class ProgressBar:
    """Plain-text progress line on stderr (rewritten in place on a terminal)."""

    def __init__(
        self,
        total: int,
        stream: Any = None,
        every_s: float = 1.0,
        max_seconds: float = math.inf,
        label: str = "",
    ) -> None:
        self.total, self.stream, self.every_s = total, stream or sys.stderr, every_s
        self.max_seconds, self.t0 = max_seconds, time.monotonic()
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.last = 0.0
        self.label = f"{label} " if label else ""  # e.g. which partition, with --workers

    def update(self, it: int, text: str, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self.last < (self.every_s if self.tty else 30.0):
            return
        self.last = now
        elapsed = now - self.t0
        by_clock = elapsed / self.max_seconds if self.max_seconds > 0 else 1.0
        frac = min(1.0, max(it / max(1, self.total), by_clock))
        bar = "#" * int(20 * frac) + "-" * (20 - int(20 * frac))
        # time left to the nearer of the two limits (a stop on success comes sooner)
        eta = f", at most {clock(elapsed * (1 - frac) / frac)} left" if 0 < frac < 1 else ""
        line = f"[{bar}] {self.label}{it} {text} ({clock(elapsed)}{eta})"
        self.stream.write(("\r" + line + "\033[K") if self.tty else line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
