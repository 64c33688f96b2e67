"""One node as a child process of ``hil run``: started, watched, stopped; never left behind.

- Each node runs in a process group of its own, so a Ctrl-C on the terminal reaches ``hil
  run`` alone, which then stops the nodes in order (``stop_in_order``).
- The kernel sends each node SIGTERM if ``hil run`` itself dies, even by SIGKILL
  (``PR_SET_PDEATHSIG``): no node outlives the launcher, none stays on a real bus.
- Its stderr goes to DIR/logs/<node>.log; stdout carries READY and PROGRESS lines only.
- A stop is SIGTERM (the node finishes its files and leaves in its safe state), then SIGKILL
  after a grace period, as ROS launch does.
"""

from __future__ import annotations

import ctypes
import os
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from hil.errors import HilError, PeerLostError

PR_SET_PDEATHSIG = 1  # linux/prctl.h
# the order a stop goes in: commands to safe first, then the plant (it writes the run), then
# the brake ECU, and the recorder last so it logs everything the others said on the way out
STOP_ORDER = ("controller", "plant", "brake-ecu", "record")
GRACE_S = {"controller": 3.0, "plant": 15.0, "brake-ecu": 3.0, "record": 5.0}


def die_with_parent() -> None:
    """In the child, before exec: SIGTERM when the parent goes, however it goes."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass  # not Linux: the launcher's own handlers still stop the nodes


def exit_text(returncode: int | None) -> str:
    if returncode is None:
        return "still running"
    if returncode < 0:
        try:
            return f"killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    return f"exit status {returncode}"


class NodeProcess:
    def __init__(self, name: str, argv: list[str], logs: Path):
        self.name = name
        self.log_path = logs / f"{name}.log"
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "hil.cli", *argv], stdout=subprocess.PIPE, stderr=self._log, bufsize=0,
            start_new_session=True, preexec_fn=die_with_parent,
        )  # fmt: skip
        self.reported = False  # its early exit has been reported

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        """Wait for the node's READY line; read the pipe unbuffered so no line hides in a buffer."""
        fd = self.proc.stdout.fileno()
        seen = b""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            if not select.select([fd], [], [], min(left, 0.2))[0]:
                continue
            chunk = os.read(fd, 4096)
            if not chunk:
                self.proc.wait()
                raise HilError(f"node {self.name} ended before it was ready ({self.exit_text()}): {self.tail()}")
            seen += chunk
            if b"READY\n" in seen:
                return
        raise PeerLostError(f"node {self.name} not ready within {timeout_s:.0f} s: {self.tail()}")

    def progress(self) -> float | None:
        """The last simulated time the node reported (``PROGRESS t`` lines), without blocking."""
        fd = self.proc.stdout.fileno()
        got = None
        while select.select([fd], [], [], 0)[0]:
            chunk = os.read(fd, 4096)
            if not chunk:
                break
            for line in chunk.decode(errors="replace").splitlines():
                if line.startswith("PROGRESS "):
                    try:
                        got = float(line.split()[1])
                    except (IndexError, ValueError):
                        pass
        return got

    def exit_text(self) -> str:
        return exit_text(self.proc.returncode)

    def tail(self, n: int = 3) -> str:
        if not self._log.closed:
            self._log.flush()
        lines = self.log_path.read_text(errors="replace").strip().splitlines()
        return " | ".join(lines[-n:]) if lines else "(no output)"

    def terminate(self) -> None:
        if self.alive:
            self.proc.terminate()

    def wait(self, timeout_s: float) -> bool:
        try:
            self.proc.wait(timeout_s)
            return True
        except subprocess.TimeoutExpired:
            return False

    def close(self) -> None:
        """Kill it if it is still there, reap it, close its pipes."""
        if self.alive:
            self.proc.kill()
        self.proc.wait()
        self._log.close()
        self.proc.stdout.close()


def stop_in_order(nodes: list[NodeProcess], *, wait_first_s: float = 0.0) -> None:
    """Let nodes end by themselves for ``wait_first_s``, then SIGTERM each in STOP_ORDER and
    wait its grace period, then SIGKILL whatever is left; every node is reaped."""
    deadline = time.monotonic() + wait_first_s
    for n in nodes:
        n.wait(max(deadline - time.monotonic(), 0.0))
    by_name = {n.name: n for n in nodes}
    for name in STOP_ORDER:
        n = by_name.get(name)
        if n is not None and n.alive:
            n.terminate()
            n.wait(GRACE_S[name])
    for n in nodes:
        n.close()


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
