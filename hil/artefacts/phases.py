"""Where a bus run's wall time went: ``timing.json``'s ``launcher_phases_s``, measured by ``hil run``.

Spans between the launcher's own stamps (the recorder's READY line, the plant's first PROGRESS
line, its END line, the last node reaped) and around each file written at the end; the end's
files are made partly at once (the merged recording and its check beside the plot and the
MF4), so ``artefacts_s`` is their wall time and the spans inside it overlap.
"""

from __future__ import annotations

import time
from contextlib import contextmanager


class Phases:
    def __init__(self):
        self.t0 = time.monotonic()
        self.spans: dict[str, float] = {}

    def span(self, name: str, start: float | None, end: float | None) -> None:
        """A span between two monotonic stamps, where both were seen."""
        if start is not None and end is not None and end >= start:
            self.spans[name] = round(end - start, 3)

    @contextmanager
    def timed(self, name: str):
        start = time.monotonic()
        try:
            yield
        finally:
            self.spans[name] = round(time.monotonic() - start, 3)

    def as_dict(self) -> dict[str, float]:
        return {**self.spans, "total_s": round(time.monotonic() - self.t0, 3)}
