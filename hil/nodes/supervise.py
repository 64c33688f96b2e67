"""Supervision of a bus run's nodes: each node a small state machine, the run's losses booked.

A node is WAITING for its start delay, then STARTING until its first heartbeat, then RUNNING.
It leaves RUNNING (or STARTING) in one of three ways, each final:

- DONE: it exited 0, having seen the plant end the run (the plant too, once it has exited);
- GONE: it exited any other way (a peer it lost, a crash, a signal, a disk);
- SILENT: alive, but its loop stood still for longer than ``silent_s`` while the run went on.

GONE and SILENT before the run's end are losses: said at once, by name, and booked in
``Losses``; the survivors go on in their safe state, except in lockstep, where the plant is
stopped at once (it cannot go on without a peer). Supervision ends when the plant has exited,
when it went silent, when it outlived its write grace, or when a stop is asked for.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

from hil.artefacts.names import RunStatus
from hil.errors import IO_ERROR_EXIT
from hil.nodes.lifetime import StopRequest
from hil.nodes.process import NodeProcess
from hil.progress import Progress

WRITE_GRACE_S = 60.0  # after its END line, the plant has this long to write its files and exit
TICK_S = 0.05  # supervision's period: a loss is said within this of the node's exit


class NodeState(Enum):
    WAITING = "waiting"
    STARTING = "starting"
    RUNNING = "running"
    DONE = "done"
    GONE = "gone"
    SILENT = "silent"


FINAL = (NodeState.DONE, NodeState.GONE, NodeState.SILENT)


@dataclass
class Losses:
    """What went wrong with the nodes, as the run's report says it."""

    lost: list[str] = field(default_factory=list)  # one line per node gone or silent
    silent: dict[str, dict] = field(default_factory=dict)  # node -> when it fell silent, its state
    io_errors: list[str] = field(default_factory=list)  # files that could not be written

    def account(self, n: NodeProcess, *, after_end: bool) -> str:
        """Book a node that exited with a failure; the line that says so."""
        n.reported = True
        if n.proc.returncode == IO_ERROR_EXIT:  # its disk: the file and the reason, from its last word
            said = (n.error or n.tail()).split(": error: ", 1)[-1]
            self.io_errors.append(text := f"node {n.name}: {said}")
            return text
        when = "after the run ended" if after_end else "before the run did"
        self.lost.append(text := f"node {n.name} ended {when} ({n.exit_text()}): {n.tail()}")
        return text

    def status(self, default: str) -> tuple[str, str]:
        if self.io_errors:
            return RunStatus.IO_ERROR, "; ".join(self.io_errors + self.lost)
        if self.lost:
            return RunStatus.NODE_LOST, "; ".join(self.lost)
        return default, ""


@dataclass
class Watch:
    """What supervision needs of the run: how its nodes start and how long a silence may be."""

    argvs: dict[str, list[str]]  # node -> its command line
    delays: dict[str, float]  # node -> seconds after the others (--start-delay)
    logs: Path
    pass_fds: tuple[int, ...]
    mode: str
    silent_s: float
    verbose: bool
    bar: Progress


class Supervisor:
    """The nodes' states, moved on every ``TICK_S`` until the run is over (``run``)."""

    def __init__(self, watch: Watch, nodes: list[NodeProcess], losses: Losses, stop: StopRequest):
        self.w, self.nodes, self.losses, self.stop = watch, nodes, losses, stop
        self.t0 = time.monotonic()
        self.state = {n.name: NodeState.STARTING for n in nodes}  # the recorder, started and READY already
        self.state |= {name: NodeState.WAITING for name in sorted(watch.argvs, key=lambda k: watch.delays.get(k, 0.0))}
        self.plant: NodeProcess | None = None

    def run(self) -> NodeProcess:
        """Start the nodes on their delays and watch them until the plant is done (or a stop is
        asked for); the plant's process. KeyboardInterrupt if stopped before the plant started."""
        try:
            while not self.stop.signum and not self.tick(time.monotonic()):
                time.sleep(TICK_S)
        finally:
            self.w.bar.close()
        if self.plant is None:
            raise KeyboardInterrupt
        return self.plant

    @property
    def running(self) -> bool:
        """The run goes on: the plant has not said END."""
        return self.plant is None or self.plant.ended is None

    def tick(self, now: float) -> bool:
        """One round: start who is due, read every node, move each node's state; True once
        supervision is over."""
        self._start_due(now)
        for n in self.nodes:
            n.read()  # before judging silence: a line that waited in the pipe is a heartbeat
            if self.w.verbose:
                n.echo()
        plant = self.plant
        if plant is not None and plant.progress_s is not None:
            self.w.bar.update(plant.progress_s)
        if plant is not None and plant.ended_at is not None and now - plant.ended_at > WRITE_GRACE_S:
            self.losses.lost.append(f"node plant did not exit {WRITE_GRACE_S:.0f} s after its run ended ({plant.ended}), "
                                    f"writing its files; process state {plant.process_state()}: stopped")  # fmt: skip
            plant.reported = True
            return True
        for n in self.nodes:
            self.state[n.name] = new = self._next(n, now)
            if n is plant and new is NodeState.SILENT:
                return True  # nothing runs the run any more
        return plant is not None and not plant.alive

    def _start_due(self, now: float) -> None:
        for name, st in self.state.items():
            if st is NodeState.WAITING and now - self.t0 >= self.w.delays.get(name, 0.0):
                n = NodeProcess(name, self.w.argvs[name], self.w.logs, pass_fds=self.w.pass_fds)
                self.nodes.append(n)
                self.state[name] = NodeState.STARTING
                if name == "plant":
                    self.plant = n
                elif self.w.mode == "realtime":
                    keep_off_plant_cpu(n.proc.pid)

    def _next(self, n: NodeProcess, now: float) -> NodeState:
        """A node's state after this round's reading."""
        st = self.state[n.name]
        if st in FINAL:
            return st
        code = n.proc.poll()
        if code == 0 or (code is not None and n is self.plant):
            return NodeState.DONE  # the plant's own exit status is the launcher's to judge
        if code is not None:
            text = self.losses.account(n, after_end=not self.running)
            if self.running:
                self._lose(n, text)
            return NodeState.GONE
        if self.running and n.silence(now) > self.w.silent_s:
            self.losses.silent[n.name] = silent = silence_report(n, self.t0)
            self.losses.lost.append(silent["text"])
            n.reported = True
            self._lose(n, silent["text"])
            return NodeState.SILENT
        return NodeState.RUNNING if n.alive_at is not None else NodeState.STARTING

    def _lose(self, n: NodeProcess, text: str) -> None:
        self.w.bar.close()
        plant = self.plant
        if self.w.mode == "lockstep" and n.name != "record" and plant is not None and n is not plant:
            # lockstep cannot go on without it: the plant ends the run as ABORTED now, rather
            # than after its peer time-out
            print(f"hil run: {text}; lockstep cannot go on: stopping the run", file=sys.stderr, flush=True)
            plant.terminate()
        else:
            print(f"hil run: {text}; the others go on in their safe state", file=sys.stderr, flush=True)


def silence_report(n: NodeProcess, t0: float) -> dict:
    """What the report says of a node alive but silent: since when, its last frame, its state."""
    state = n.process_state()
    since = (n.alive_at if n.alive_at is not None else n.started) - t0
    sent = (f"its last frame sent at t = {n.last_sent_sim_s:.2f} s simulated, {n.sent_at - t0:.1f} s after the nodes started"
            if n.sent_at is not None and n.frames_sent else "no frame sent")  # fmt: skip
    when = f"went silent {since:.1f} s after the nodes started" if n.alive_at is not None else "stopped during its start-up"
    text = f"node {n.name} {when} and stayed so ({sent}; alive, not answering, process state {state})"
    return {"node": n.name, "silent_since_s": round(since, 3), "last_sent_sim_s": n.last_sent_sim_s,
            "frames_sent": n.frames_sent, "process_state": state, "text": text}  # fmt: skip


def keep_off_plant_cpu(pid: int) -> None:
    """In real time the plant takes the last CPU for itself (see hil.nodes.plant_node); everything
    else stays off it, so no kernel work of another process sits between the plant and a deadline."""
    n = os.cpu_count() or 1
    if n >= 2:
        try:
            os.sched_setaffinity(pid, set(range(n - 1)))
        except OSError:
            pass  # not permitted, or the process is gone: the run goes on, misses will show it
