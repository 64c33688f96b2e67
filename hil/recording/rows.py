"""A node's rows, sent to its recording in batches from a background thread.

A node appends one row per control period (``add``, a list append: nothing in its loop waits
for rerun) and the batch since the last send goes out about every ``flush_s`` of wall time, so
a node killed hard loses at most that much. The thread does the column building (about 0.1 ms
per entity and batch); a real-time node also lowers Python's thread switch interval
(``sys.setswitchinterval``) so the thread never holds the interpreter across a deadline.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable

import numpy as np

from hil.recording.stream import Recording

FLUSH_S = 1.0
FLUSH_WAIT_S = 5.0  # a batch not on disk after this long: the disk is failing (RunIOError, raised by close)


class RowLog:
    """``write(rec, table, extras)`` turns a batch (rows stacked as a float array, and the
    per-row extras such as a controller's diagnostics) into columns on ``rec``."""

    def __init__(self, rec: Recording, write: Callable[[Recording, np.ndarray, list], None], *, flush_s: float = FLUSH_S):
        self.rec = rec
        self._write = write
        self.flush_s = flush_s
        self._rows: list[tuple] = []
        self._extras: list = []
        self._sent = 0
        self._next = time.monotonic() + flush_s
        self._queue: queue.Queue = queue.Queue()
        self.error: BaseException | None = None  # a failed send, surfaced by close()
        self._thread = threading.Thread(target=self._run, name="recording", daemon=True)
        self._thread.start()

    def add(self, row: tuple, extra=None) -> None:
        self._rows.append(row)
        self._extras.append(extra)
        if time.monotonic() >= self._next:
            self.flush()

    def flush(self) -> None:
        n = len(self._rows)
        if n > self._sent:
            self._queue.put((self._rows[self._sent:n], self._extras[self._sent:n]))
            self._sent = n
        self._next = time.monotonic() + self.flush_s

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            rows, extras = item
            try:
                self._write(self.rec, np.array(rows, dtype=float), extras)
                self.rec.flush(FLUSH_WAIT_S)
            except BaseException as exc:  # noqa: BLE001 - kept, and raised by close(): never lost silently
                self.error = self.error or exc

    def close(self) -> None:
        """Send what is left, wait for the thread, close the file; raise what the thread hit."""
        self.flush()
        self._queue.put(None)
        self._thread.join()
        self.rec.close()
        if self.error is not None:
            raise self.error
