"""One node as a child process of ``hil run``: started, watched, stopped; never left behind.

- Each node runs in a process group of its own, so a Ctrl-C on the terminal reaches ``hil
  run`` alone, which then stops the nodes in order (``stop_in_order``).
- The kernel sends each node SIGTERM if ``hil run`` itself dies, even by SIGKILL
  (``PR_SET_PDEATHSIG``): no node outlives the launcher, none stays on a real bus.
- Its stdout and stderr go to DIR/logs/<node>.log, each line stamped (a plugin's ``print``
  too); hil run's channel is a pipe of its own (``hil.nodes.channel``): READY, PROGRESS t (the
  plant's simulated time), ALIVE (the heartbeat, ``hil.nodes.node.Heartbeat``), END (the plant's
  run is over) and ERROR (a node's last word, which reaches hil run even when its log's disk is
  full). Nothing a node prints can be taken for one of them.
- A node whose heartbeat stops while its process lives is silent, not dead: ``silence`` says
  since when, and ``process_state`` what the kernel says it is doing (stopped, sleeping on a
  lock...).
- A stop is SIGTERM (the node finishes its files and leaves in its safe state), then SIGKILL
  after a grace period, as ROS launch does.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

from hil.errors import HilError, PeerLostError
from hil.nodes.channel import CHANNEL_ENV, STAMP
from hil.nodes.lifetime import NAME_PREFIX, die_with_parent
from hil.nodes.forked import ForkedNode, can_fork

_STATES = {"R": "running", "S": "sleeping", "D": "in uninterruptible I/O", "T": "stopped by a signal",
           "t": "stopped by a debugger", "Z": "exited, not reaped", "X": "dead"}  # proc(5)  # fmt: skip
# the order a stop goes in: commands to safe first, then the plant (it writes the run), then
# the brake ECU, then the restbus (the aircraft's bus outlives the ECU under test), and the
# recorder last so it logs everything the others said on the way out
STOP_ORDER = ("controller", "plant", "brake-ecu", "restbus", "record")
GRACE_S = {"controller": 3.0, "plant": 15.0, "brake-ecu": 3.0, "restbus": 3.0, "record": 5.0}


def node_role(pid: int) -> str | None:
    """The node role of process ``pid`` by its name (``name_this_process``), or None."""
    try:
        comm = Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return None
    role = comm[len(NAME_PREFIX):] if comm.startswith(NAME_PREFIX) else None
    return role if role in STOP_ORDER else None  # every role, in the order a stop goes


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
    def __init__(self, name: str, argv: list[str], logs: Path, *, pass_fds: tuple[int, ...] = ()):
        self.name = name
        self.log_path = logs / f"{name}.log"
        self._log = open(self.log_path, "w")
        read_end, write_end = os.pipe()  # the node's channel: its words, apart from whatever it prints
        env = {**os.environ, CHANNEL_ENV: str(write_end)}
        fds = (*pass_fds, write_end)
        try:
            if can_fork():  # hil run's own imports are the node's: no new interpreter (hil.nodes.forked)
                self.proc = ForkedNode(argv, log=self._log, pass_fds=fds, env=env, before_exec=die_with_parent)
            else:
                self.proc = subprocess.Popen(
                    [sys.executable, "-m", "hil.cli", *argv], stdout=self._log, stderr=self._log, start_new_session=True,
                    preexec_fn=die_with_parent, pass_fds=fds, env=env,
                )  # fmt: skip
        except BaseException:
            os.close(read_end)
            raise
        finally:
            os.close(write_end)
        self.channel = open(read_end, "rb", buffering=0)
        self.started = time.monotonic()
        self.reported = False  # its early exit (or its silence) has been reported
        self._pending = b""
        self.ready = False
        self.progress_s: float | None = None  # PROGRESS: the last simulated time it reported
        self.ready_at: float | None = None  # monotonic times of its READY and first PROGRESS lines
        self.first_progress_at: float | None = None
        self.alive_at: float | None = None  # monotonic time of its last heartbeat
        self.frames_sent = 0
        self.sent_at: float | None = None  # monotonic time its count of frames sent last grew
        self.last_sent_sim_s: float | None = None
        self.ended: str | None = None  # END: the plant's run is over (its reason)
        self.ended_at: float | None = None
        self.error: str | None = None  # ERROR: the node's last word
        self._stopped_since: float | None = None
        self._echoed = 0  # bytes of its log shown so far (--verbose)

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def read(self) -> None:
        """Take every line the node has written so far, without blocking."""
        if self.channel.closed:
            return
        fd = self.channel.fileno()
        while select.select([fd], [], [], 0)[0]:
            try:
                chunk = os.read(fd, 65536)
            except OSError:
                return
            if not chunk:
                return
            self._pending += chunk
            *lines, self._pending = self._pending.split(b"\n")
            for line in lines:
                self._line(line.decode(errors="replace").strip())

    def _line(self, line: str) -> None:
        word, _, rest = line.partition(" ")
        now = time.monotonic()
        try:
            if word == "READY":
                self.ready, self.ready_at = True, now
            elif word == "PROGRESS":
                self.progress_s = float(rest)
                self.first_progress_at = self.first_progress_at or now
            elif word == "ALIVE":
                sent, sim = rest.split()
                self.alive_at = now
                if int(sent) != self.frames_sent or self.sent_at is None:
                    self.frames_sent, self.sent_at, self.last_sent_sim_s = int(sent), now, float(sim)
            elif word == "END":
                self.ended, self.ended_at = rest or "ended", now
            elif word == "ERROR":
                self.error = rest
        except ValueError:
            pass  # a line cut short by a killed node: the next one says the same

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        """Wait for the node's READY line."""
        deadline = time.monotonic() + timeout_s
        fd = self.channel.fileno()
        while (left := deadline - time.monotonic()) > 0:
            select.select([fd], [], [], min(left, 0.2))
            self.read()
            if self.ready:
                return
            if not self.alive:
                self.proc.wait()
                raise HilError(f"node {self.name} ended before it was ready ({self.exit_text()}): {self.tail()}")
        raise PeerLostError(f"node {self.name} not ready within {timeout_s:.0f} s: {self.tail()}")

    def progress(self) -> float | None:
        """The last simulated time the node reported (``PROGRESS t`` lines), without blocking."""
        self.read()
        return self.progress_s

    def silence(self, now: float) -> float:
        """Seconds since its last heartbeat; 0 once it has exited (that is an exit, not a
        silence). Before its first heartbeat it is starting up, which is the start-up limit's
        business, unless the kernel says it is stopped (SIGSTOP, a debugger): then since when."""
        if not self.alive:
            return 0.0
        if self.alive_at is not None:
            return now - self.alive_at
        if self._state_code() in ("T", "t"):
            self._stopped_since = self._stopped_since or now
            return now - self._stopped_since
        self._stopped_since = None
        return 0.0

    def _state_code(self) -> str:
        try:
            stat = Path(f"/proc/{self.proc.pid}/stat").read_text()
            return stat[stat.rindex(")") + 2]
        except (OSError, ValueError, IndexError):
            return "?"

    def process_state(self) -> str:
        """What the kernel says the process is doing (``/proc/PID/stat`` and ``wchan``)."""
        code = self._state_code()
        if code == "?":
            return "unknown (no /proc entry)"
        what = _STATES.get(code, "?")
        try:
            wchan = Path(f"/proc/{self.proc.pid}/wchan").read_text().strip()
        except OSError:
            wchan = ""
        return f"{code} ({what}{f', waiting in {wchan}' if wchan and wchan != '0' and code in 'SD' else ''})"

    def exit_text(self) -> str:
        return exit_text(self.proc.returncode)

    def tail(self, n: int = 3) -> str:
        """The end of its log; and its ERROR line where the log does not have it (a full disk)."""
        try:
            if not self._log.closed:
                self._log.flush()
            lines = [STAMP.sub("", line) for line in self.log_path.read_text(errors="replace").strip().splitlines()[-n:]]
        except OSError:
            lines = []
        if self.error and self.error not in lines:
            lines.append(self.error)
        return " | ".join(lines) if lines else "(no output)"

    def echo(self) -> None:
        """What the node wrote to its log since the last call, each whole line on stderr behind
        its name (``hil run --verbose``)."""
        try:
            with open(self.log_path, "rb") as fh:
                fh.seek(self._echoed)
                chunk = fh.read()
        except OSError:
            return
        whole = chunk.rfind(b"\n") + 1
        if not whole:
            return
        self._echoed += whole
        text = "".join(f"[{self.name}] {line}\n" for line in chunk[:whole].decode(errors="replace").splitlines())
        try:
            sys.stderr.write(text)
            sys.stderr.flush()
        except (OSError, ValueError):
            pass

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
        self.read()  # its last words (an ERROR line written on the way out)
        try:
            self._log.close()
        except OSError:
            pass  # a log on a full disk: what it had is what there is
        self.channel.close()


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
