"""How a process of the rig lives and goes: its name among the processes, its death with its
parent, and signals taken as a request to stop. Below everything that starts processes (the
launcher, the namespaces, the live view), so that none of them imports another for these."""

from __future__ import annotations

import ctypes
import signal
import threading

PR_SET_PDEATHSIG = 1  # linux/prctl.h
PR_SET_NAME = 15
NAME_PREFIX = "hil-"  # a node's process name (comm, what ps -e, top and pgrep show): hil-plant...


def name_this_process(role: str) -> None:
    """Name this process ``hil-<role>``: a node forked from ``hil run`` keeps its launcher's
    command line, so its name is what tells it apart (``pgrep -x hil-controller``)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_NAME, (NAME_PREFIX + role)[:15].encode(), 0, 0, 0)
    except (OSError, AttributeError):
        pass  # not Linux: the name stays the interpreter's


def die_with_parent() -> None:
    """In the child, before exec: SIGTERM when the parent goes, however it goes."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass  # not Linux: the launcher's own handlers still stop the nodes


class StopRequest:
    """SIGTERM, SIGINT and SIGHUP become a request the process acts on (``hil run``: an ordered
    stop; ``hil record``, ``hil check``: finish the file or the report), not an exit that leaves
    children or half a file behind. Restores the handlers on exit. Off the main thread (a test
    calling a command from a thread) signals cannot be caught: it does nothing there."""

    SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)

    def __init__(self):
        self.signum: int | None = None
        self._old = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._old[s] = signal.signal(s, self._set)
        return self

    def is_set(self) -> bool:
        return self.signum is not None

    def _set(self, signum, frame) -> None:
        self.signum = signum

    def __exit__(self, *exc) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum else ""
