"""What a node says to ``hil run``, on a channel of its own: never its stdout.

A node's words (READY, ALIVE, PROGRESS, END, ERROR: docs/nodes.md, "The launcher's channel")
go to a pipe ``hil run`` gives it, named by the descriptor in ``CHANNEL_ENV``. Its stdout and
stderr, a plugin's ``print`` included, go to the node's log, each line stamped with the time it
was written, so nothing a controller prints can be read as a node's word or be lost. A node
started by hand (``hil plant ...`` outside ``hil run``) has no channel: its words go to stdout.
"""

from __future__ import annotations

import io
import os
import re
import sys
import threading
import time

CHANNEL_ENV = "HIL_CHANNEL_FD"
STAMP = re.compile(r"^\d\d:\d\d:\d\d\.\d{3} ")  # what StampedLines puts before each line of a log
_lock = threading.Lock()  # the heartbeat's thread and the node's loop both speak


def channel_fd() -> int | None:
    """The channel's descriptor in this process, or None where there is none."""
    try:
        fd = int(os.environ.get(CHANNEL_ENV, ""))
        os.fstat(fd)
    except (ValueError, OSError):
        return None
    return fd


def say(word: str) -> None:
    """One line on the channel; lost without a word where ``hil run`` has gone (it reads no more)."""
    fd = channel_fd()
    if fd is None:
        print(word, flush=True)
        return
    data = (word.replace("\n", " ") + "\n").encode()
    with _lock:
        try:
            while data:
                data = data[os.write(fd, data):]
        except OSError:
            pass  # hil run gone (EPIPE): the node's own supervision ends it


class StampedLines(io.TextIOBase):
    """A text stream that writes each line to ``fd`` with the wall-clock time it was written in
    front (``09:41:07.512``), as one write: a node's log, which several streams share."""

    def __init__(self, fd: int):
        self._fd = fd
        self._pending = ""
        self._lock = threading.Lock()

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        with self._lock:
            self._pending += text
            if "\n" in self._pending:
                *lines, self._pending = self._pending.split("\n")
                self._emit(lines)
        return len(text)

    def flush(self) -> None:
        with self._lock:
            if self._pending:
                self._emit([self._pending])
                self._pending = ""

    def _emit(self, lines: list[str]) -> None:
        now = time.time()
        stamp = time.strftime("%H:%M:%S", time.localtime(now)) + f".{int(now % 1 * 1000):03d} "
        data = "".join(f"{stamp}{line}\n" for line in lines).encode(errors="backslashreplace")
        try:
            while data:
                data = data[os.write(self._fd, data):]
        except OSError:
            pass  # the log's disk: the node's words still reach hil run on the channel

    def fileno(self) -> int:
        return self._fd


def stamp_output() -> None:
    """In a node under ``hil run``: stdout and stderr both to the node's log (descriptor 2), each
    line stamped. Descriptor 1 goes there too, so what a library writes below Python is kept
    (unstamped)."""
    if channel_fd() is None:
        return
    os.dup2(2, 1)
    sys.stdout = StampedLines(1)
    sys.stderr = StampedLines(2)
