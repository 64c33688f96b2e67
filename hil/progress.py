"""A one-line progress bar on the terminal, for commands that run longer than a second or two.

Drawn on stderr, and only when stdout is a terminal: in CI logs and pipes (and when stdout is
parsed) it stays silent. Redrawn at most ten times a second, so it costs nothing in a loop.
"""

from __future__ import annotations

import sys
import time

WIDTH = 30
MIN_REDRAW_S = 0.1


def wanted() -> bool:
    return sys.stdout.isatty() and sys.stderr.isatty()


class Progress:
    """``update(done)`` of ``total`` (simulated seconds, cases...), ``close()`` to finish."""

    def __init__(self, total: float, label: str, *, unit: str = "s", enabled: bool | None = None):
        self.total = max(float(total), 1e-9)
        self.label = label
        self.unit = unit
        self.enabled = wanted() if enabled is None else enabled
        self._start = time.monotonic()
        self._last = 0.0
        self.note = ""

    def update(self, done: float, note: str | None = None) -> None:
        if note is not None:
            self.note = note
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last < MIN_REDRAW_S and done < self.total:
            return
        self._last = now
        f = min(max(done / self.total, 0.0), 1.0)
        bar = "#" * round(f * WIDTH) + "-" * (WIDTH - round(f * WIDTH))
        elapsed = now - self._start
        eta = f" eta {elapsed * (1 - f) / f:5.1f} s" if 0 < f < 1 else ""
        unit = f" {self.unit}" if self.unit else ""
        sys.stderr.write(f"\r{self.label} [{bar}] {done:.0f}/{self.total:.0f}{unit}{eta} {self.note}\x1b[K")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\r\x1b[K")
            sys.stderr.flush()
