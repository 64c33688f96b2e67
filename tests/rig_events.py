"""What the rig itself says about its run, for the tests that run it on the wall clock.

A real-time test measures a window that lies inside the rig's run, and it learns where the run
is from the rig, never from a sleep: the plant's PLANT_STATUS on the bus, decoded through the
rig's codec (DLC and CRC good, so a corrupt frame cannot move a window):

- the run starts with the first PLANT_STATUS in Phase ROLLING (in real time the plant sends it
  at period 0, just after that period's sensor frames; before that it announces itself with
  Phase INIT; in lockstep its "go" at the start barrier is ROLLING too);
- its SimTime says how far the run has got;
- the run ends with the first PLANT_STATUS in Phase STOPPED or later (the plant sends it three
  times).

Every time here is a receive stamp (the kernel's, on udp_multicast, in ``time.time()``'s
epoch): a listener that falls behind reads the same stamps, so these times hold on a loaded
machine. ``RunEvents`` takes frames from a live bus (a driver inside the rig's namespace) or
from the recorder's ``bus.log`` as hil run writes it (``BusLogTail``: a test in the host's
namespace, where hil run's private bus cannot be opened).
"""

from __future__ import annotations

import io
import subprocess
import time
from collections import Counter
from pathlib import Path

import can

from hil.bus.codec import RigCodec, load_codec
from hil.bus.signals import Phase


class RunEvents:
    """The run as the rig reports it; feed every frame to ``observe``."""

    def __init__(self, codec: RigCodec | None = None):
        self.codec = codec or load_codec()
        self._status_id = self.codec.frame_id("PLANT_STATUS")
        self._names = {self.codec.frame_id(n): n for n in self.codec.message_names()}
        self.rolling_s: float | None = None  # stamp of the first sound PLANT_STATUS Phase ROLLING
        self.end_s: float | None = None  # stamp of the first sound PLANT_STATUS Phase >= STOPPED
        self.end_phase: Phase | None = None
        self.sim_time_s = 0.0  # SimTime of the last sound ROLLING PLANT_STATUS
        self.after_rolling: Counter = Counter()  # frames per message from the first ROLLING on
        self.first_after_rolling: dict[str, float] = {}  # stamp of each message's first such frame
        self.last_seen: dict[str, float] = {}  # stamp of each message's last frame, any phase
        self._tail: BusLogTail | None = None  # watch_bus_log's place in bus.log, kept between calls

    @property
    def rolling(self) -> bool:
        return self.rolling_s is not None

    @property
    def ended(self) -> bool:
        return self.end_s is not None

    def observe(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_extended_id:
            return
        name = self._names.get(msg.arbitration_id)
        if name is None:
            return
        self.last_seen[name] = msg.timestamp
        if msg.arbitration_id == self._status_id and not self.ended:
            dec = self.codec.decode(msg)
            if dec.ok:
                phase = Phase(int(dec.values["Phase"]))
                if phase == Phase.ROLLING:
                    if self.rolling_s is None:
                        self.rolling_s = msg.timestamp
                    self.sim_time_s = float(dec.values["SimTime"])
                elif phase >= Phase.STOPPED:
                    self.end_s, self.end_phase = msg.timestamp, phase
        if self.rolling and not self.ended:
            self.after_rolling[name] += 1
            self.first_after_rolling.setdefault(name, msg.timestamp)

    def window(self) -> dict:
        """The run's window, for a test's report."""
        return {"rolling_s": self.rolling_s, "end_s": self.end_s, "end_phase": None if self.end_phase is None else self.end_phase.name,
                "run_s": None if not (self.rolling and self.ended) else self.end_s - self.rolling_s, "sim_time_s": self.sim_time_s}  # fmt: skip

    def inside(self, start_s: float, stop_s: float) -> str | None:
        """None if [start_s, stop_s] (wall stamps) lies inside [ROLLING, end]; else why not."""
        if not self.rolling:
            return "the rig never reported ROLLING"
        if start_s < self.rolling_s:
            return f"it began {self.rolling_s - start_s:.3f} s before the plant's first ROLLING"
        if self.ended and stop_s > self.end_s:
            return f"it ended {stop_s - self.end_s:.3f} s after the plant's end of run ({self.end_phase.name})"
        if not self.ended:
            return "the rig never reported the end of its run"
        return None


class BusLogTail:
    """The complete lines the recorder has written to a candump ``.log`` so far, as frames. The
    recorder flushes every 0.5 s (``hil.nodes.recorder.FLUSH_S``), so a reader learns of an event
    at most about that late; the stamps are the recorder's receive times all the same."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._offset = 0

    def read(self) -> list[can.Message]:
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self._offset)
                chunk = fh.read()
        except FileNotFoundError:
            return []
        end = chunk.rfind(b"\n")
        if end < 0:
            return []
        self._offset += end + 1
        text = chunk[: end + 1].decode("ascii", errors="replace")
        return list(can.CanutilsLogReader(io.StringIO(text)))


def watch_bus_log(out: Path, proc: subprocess.Popen, until, *, events: RunEvents | None = None, timeout_s: float = 300.0,
                  what: str = "the event") -> RunEvents:  # fmt: skip
    """Follow ``out/bus.log`` (hil run's recorder) until ``until(events)`` holds; fails naming
    ``what`` if hil run exits first or ``timeout_s`` passes (the start-up limit's order: a node
    takes about 1 s to start here, far more in a micro-VM or on a loaded runner)."""
    events = events or RunEvents()
    tail = events._tail = events._tail or BusLogTail(Path(out) / "bus.log")
    deadline = time.monotonic() + timeout_s
    while True:
        for msg in tail.read():
            events.observe(msg)
        if until(events):
            return events
        if proc.poll() is not None:
            raise AssertionError(f"hil run exited ({proc.returncode}) before {what}; the rig said {events.window()}")
        if time.monotonic() > deadline:
            raise AssertionError(f"no {what} within {timeout_s:g} s; the rig said {events.window()}")
        time.sleep(0.1)


def run_events_of(bus_log: Path) -> RunEvents:
    """The events of a finished run, from its whole bus.log."""
    events = RunEvents()
    with can.LogReader(str(bus_log)) as reader:
        for msg in reader:
            events.observe(msg)
    return events
