"""What every bus node shares: sending with counter and CRC, receiving through E2E supervision,
telling its own echoes from another sender on its ids, counting everything, and stopping
cleanly on SIGINT/SIGTERM.

A corrupt, late, repeated or unknown frame never raises here: it is counted by reason and the
node carries on. A node acts on a message only while its supervision is VALID (``valid``).

Own ids: udp_multicast hands a sender its own frames back, SocketCAN does not. A frame on one of
the node's own ids is its echo only if the node sent exactly those bytes (the last few sends
per id are remembered); anything else is a second sender on a rig id, which on a real bus means
two nodes fighting over one message. It is counted (``foreign_senders``) and logged once per
message, never acted on.

Start-up: nodes meet at a start barrier before period 0 (see ``hil.nodes.plant_node``): until the
run starts, each announces itself on the bus with its status message, and only the start-up
limit (``STARTUP_TIMEOUT_S``, generous) applies. Run-time time-outs start with the run.
"""

from __future__ import annotations

import errno
import os
import signal
import sys
import time
from collections import defaultdict, deque
from collections.abc import Callable
from pathlib import Path

import can

from hil.bus.codec import EFF_FLAG, Decoded, RigCodec, frame_key
from hil.bus.e2e import E2EStatus, MessageSupervisor, SupervisionConfig
from hil.bus.signals import SignalRanges
from hil.bus.sockopts import drop_in_kernel
from hil.errors import ConfigError
from hil.nodes.channel import channel_fd, say

_ACCEPTED = (E2EStatus.OK, E2EStatus.OK_SOME_LOST)
# A dead peer, from the DBC's cycle time of the message it should send (docs/nodes.md, "Supervision and safe states"):
REALTIME_PEER_CYCLES = 5  # real time: one lost frame and the E2E age limit (3 cycles) plus the
# scheduling jitter seen here (latency max 16 ms): 50 ms for a 10 ms message
LOCKSTEP_PEER_CYCLES = 500  # lockstep: an answer takes about 1 ms here, but up to 0.8 s was seen in
# the micro-VM (four nodes on two emulated CPUs, 30 times slower): 5 s for a 10 ms message. Under
# hil run a peer that dies is seen at once anyway (its exit); this is for one that hangs, or
# nodes run apart
STARTUP_TIMEOUT_S = 300.0  # wall time nodes wait for each other at the start barrier: a node
# takes about 1 s to import and build on this machine and 40-60 s in the micro-VM (30-odd times
# slower); 300 s covers a loaded CI runner with room, and names who is missing when it expires.
ANNOUNCE_PERIOD_S = 0.1  # how often a waiting node says it is there (PLANT_STATUS's cycle)
PEER_LOST_EXIT = 3  # a node's exit status when it ends because a peer it needs never came or left
ECHO_MEMORY = 64  # sends remembered per own id: covers the echo delay at 100 frames/s with room
ENOBUFS_RETRIES = 20  # a full transmit queue drains in well under a frame time per retry...
ENOBUFS_BACKOFF_S = 0.0005  # ... so 20 retries 0.5 ms apart (10 ms, one cycle) before giving up
HEARTBEAT_S = 0.2  # a line at most this often: 100 bytes a second per node, a syscall every 200 ms


class Heartbeat:
    """``ALIVE <frames sent> <simulated time of the last send>`` on hil run's channel, at most
    every HEARTBEAT_S, from the node's own loop (never a thread: a deadlocked loop must fall
    silent). hil run tells a node that is alive but stuck (stopped, deadlocked) from one that
    died by these lines (``hil.nodes.process``). Only where there is a channel (under hil run):
    a node run by hand keeps its stdout quiet."""

    def __init__(self):
        self.on = channel_fd() is not None
        self._next = 0.0

    def __call__(self, sent: int, last_sent_sim_s: float) -> None:
        if self.on and (now := time.monotonic()) >= self._next:
            self._next = now + HEARTBEAT_S
            say(f"ALIVE {sent} {last_sent_sim_s:.3f}")


class Node:
    def __init__(self, name: str, bus: can.BusABC, codec: RigCodec, config: SupervisionConfig = SupervisionConfig(),
                 *, sends: tuple[str, ...] = (), receives: tuple[str, ...] = (), sends_for: tuple[str, ...] = (),
                 hears: tuple[str, ...] = (), own_socket: bool = True):  # fmt: skip
        """``sends_for``: other DBC nodes whose messages this node sends too; ``hears``: messages it
        takes though the DBC does not name it a receiver (the restbus node sends for the aircraft's
        computers the rig stands in for, and follows the plant's periods and phase). Without
        ``own_socket`` it only sends, on a bus another node reads (``echoes_of``), whose kernel
        filter it leaves alone."""
        self.name = name
        self.bus = bus
        self.codec = codec
        self.tx = [m for m in codec.message_names() if name in codec.senders(m) or set(sends_for) & set(codec.senders(m))]
        self.rx = [m for m in codec.message_names() if name in codec.receivers(m) or m in hears]
        for role, needed, have in (("senders", sends, self.tx), ("receivers", receives, self.rx)):
            for m in needed:
                if m not in have:
                    got = ", ".join(sorted(getattr(codec, role)(m))) if m in codec.message_names() else "no such message"
                    raise ConfigError("DBC", f"{m} {role}", f"{name} among them", got)
        self._tx_ids = {codec.frame_id(m) for m in self.tx}
        self._rx_ids = {codec.frame_id(m) for m in self.rx}
        self._known_ids = {codec.frame_id(m) for m in codec.message_names()}
        self.supervisors = {m: MessageSupervisor(codec.cycle_time_s(m), config) for m in self.rx}
        self.latest: dict[str, Decoded] = {}
        self._counter = {m: 0 for m in self.tx}
        self.sent: dict[str, int] = defaultdict(int)
        self.announced: dict[str, int] = defaultdict(int)
        self.received: dict[str, int] = defaultdict(int)
        self.rejected: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
        self._sent_data = {fid: deque(maxlen=ECHO_MEMORY) for fid in self._tx_ids}
        self._names = {codec.frame_id(m): m for m in codec.message_names()}
        self.own_echoes = 0
        self.foreign: dict[str, int] = defaultdict(int)
        self.unknown = 0
        self.not_for_us = 0
        self.error_frames = 0
        self.tx_retries = 0
        self.tx_dropped: dict[str, int] = defaultdict(int)
        self.ranges = SignalRanges(codec.db)
        self.saturated: dict[str, int] = defaultdict(int)  # "MESSAGE.Signal" -> frames sent with it saturated
        self.stopping = False
        self.kernel_filtered = self.drop_foreign_traffic() if own_socket else False
        # fault injection in this node's sending (the scenario's [faults]); see hil.inject.injector.
        # It works on frames and values before they reach the bus, so it works on every transport.
        self.faults = None
        self.sim_time_s = 0.0  # the sending node keeps this at its simulated time, for the faults' schedule
        self.run_id: str | None = None  # stamps what the node writes (hil run passes it to every node)
        self.frames_sent = 0  # the run's frames and the announcements, for the heartbeat
        self.last_sent_sim_s = 0.0
        self._heartbeat = Heartbeat()
        # frames on these ids go as they are to their handler (id -> handler(msg, now)), ahead of
        # the DBC's: the brake ECU's diagnostic link (hil.diag.link) on the run's own bus
        self.raw: dict[int, Callable[[can.Message, float], None]] = {}

    def beat(self) -> None:
        """Called from the node's loop: hil run's sign that the loop still turns."""
        self._heartbeat(self.frames_sent, self.last_sent_sim_s)

    def drop_foreign_traffic(self) -> bool:
        """On SocketCAN, have the kernel drop the DBC's messages this node neither reads nor
        sends (``hil.bus.sockopts``); unknown ids still arrive to be counted. True if set."""
        others = self._known_ids - self._rx_ids - self._tx_ids
        if not drop_in_kernel(self.bus, sorted(k for k in others if not k & EFF_FLAG)):  # the filters drop 11-bit ids
            return False
        # what the socket queued between its opening and the filter, the other nodes' start-up
        # traffic, is no frame of this node's yet (the barrier's announcements repeat): dropped
        # here too, so a frame the filter would have kept out is never sorted out by hand
        for _ in range(100_000):
            if self.bus.recv(0.0) is None:
                break
        return True

    def echoes_of(self, sibling: Node) -> None:
        """``sibling`` sends on this node's bus object (the plant sends the restbus in lockstep):
        what udp_multicast loops back of its frames is this node's own echo, not a foreign sender."""
        self._tx_ids |= sibling._tx_ids
        self._sent_data.update(sibling._sent_data)

    def reset_supervision(self, messages: tuple[str, ...] | None = None) -> None:
        """Fresh supervision for ``messages`` (default: every received message): the start
        barrier's frames are not part of the run's sequence (lockstep counters restart at
        period 0)."""
        for m in self.supervisors if messages is None else messages:
            sup = self.supervisors[m]
            self.supervisors[m] = MessageSupervisor(sup.cycle_s, sup.config, sup.name)
            self.latest.pop(m, None)

    # ------------------------------------------------------------------ lifecycle
    def install_signal_handlers(self) -> None:
        def stop(signum, frame):
            self.stopping = True

        signal.signal(signal.SIGINT, stop)
        signal.signal(signal.SIGTERM, stop)

    @staticmethod
    def announce_ready() -> None:
        """The launcher waits for this line before starting the next node (a UDP frame sent
        before a receiver has joined the group is lost)."""
        say("READY")

    # ------------------------------------------------------------------ sending
    def send(self, message: str, values: dict, counter: int | None = None, *, announce: bool = False) -> can.Message:
        """Encode and send; ``announce`` marks a start-barrier frame, counted apart from the
        run's frames (``announced``), since peers still starting cannot be expected to see it."""
        if counter is None:
            counter = self._counter[message]
            self._counter[message] = (counter + 1) & 0xF
        # one policy for every value a node sends: saturate at the DBC's range and count it, so
        # nothing a node computes (a plugin's yaw moment, a position far off the runway, a NaN
        # in a status value) raises in its loop; commands are already within the aircraft's
        # limits here (controllers.guard), flagged where they were not. Before the faults, as a
        # sensor saturates before its wiring fails; the injector saturates what it changes.
        values, clipped = self.ranges.clamp(message, values) if isinstance(values, dict) else (values, ())
        for sig in clipped:
            self.saturated[f"{message}.{sig}"] += 1
        faults = self.faults if not announce else None
        if faults is not None:
            values = faults.values(message, values, self.sim_time_s)
        msg = self.codec.encode(message, values, counter)
        frames = [msg] if faults is None else faults.frames(message, msg, self.sim_time_s)
        delivered = [self._transmit(message, frame) for frame in frames]
        if not frames or any(delivered):  # a frame a fault dropped counts as sent (the fault is counted)
            (self.announced if announce else self.sent)[message] += 1
        return msg

    def send_due(self) -> None:
        """Frames a fault injector held back (a delay fault) whose time has come."""
        if self.faults is not None:
            for message, frame in self.faults.due(self.sim_time_s):
                self._transmit(message, frame)

    def _transmit(self, message: str, msg: can.Message) -> bool:
        """Put one frame on the bus; False if the transmit queue refused it for good."""
        for attempt in range(ENOBUFS_RETRIES + 1):
            try:
                self.bus.send(msg)
                break
            except can.CanOperationError as exc:
                # ENOBUFS: the interface's transmit queue is full. A real bus under load (or a
                # small txqueuelen) does this; wait a moment and retry, never crash the node.
                if getattr(exc, "error_code", None) != errno.ENOBUFS and "No buffer space" not in str(exc):
                    raise
                if attempt == ENOBUFS_RETRIES:
                    self.tx_dropped[message] += 1
                    return False
                self.tx_retries += 1
                time.sleep(ENOBUFS_BACKOFF_S)
        self._sent_data[frame_key(msg)].append(bytes(msg.data))
        self.frames_sent += 1
        self.last_sent_sim_s = self.sim_time_s
        return True

    # ------------------------------------------------------------------ receiving
    def poll(self, timeout_s: float, now_s: float | None = None) -> Decoded | None:
        """One frame if it is one this node takes and it passed the frame's E2E checks, else
        None. ``now_s`` is the supervision time: simulated time in lockstep; None in real
        time, for the wall clock read when the frame arrived. Whether the message's
        supervision is VALID is the caller's to ask (``valid``): a lockstep node must see the
        frame of its period even while supervision is INVALID, to answer it safely. Every
        node's loop polls, so this is where its heartbeat comes from."""
        self.beat()
        msg = self.bus.recv(timeout_s)
        if msg is None:
            return None
        return self._receive(msg, now_s)

    def poll_all(self, now_s: float | None = None, max_frames: int = 512) -> list[Decoded]:
        """Every frame waiting now (up to ``max_frames``, so a babbling sender cannot hold a
        real-time loop), and of those the ones this node takes: a rejected or foreign frame does
        not stop the draining, as it would a loop on ``poll``."""
        self.beat()
        taken = []
        for _ in range(max_frames):
            msg = self.bus.recv(0.0)
            if msg is None:
                break
            dec = self._receive(msg, now_s)
            if dec is not None:
                taken.append(dec)
        return taken

    def _receive(self, msg: can.Message, now_s: float | None) -> Decoded | None:
        if now_s is None:
            now_s = time.monotonic()
        if msg.is_error_frame:
            self.error_frames += 1  # the controller's report of a bus error, not data
            return None
        fid = frame_key(msg)  # 29-bit ids marked: a 29-bit 0x110 is not the 11-bit 0x110
        if fid in self.raw:
            self.raw[fid](msg, now_s)
            return None
        if fid in self._tx_ids:
            self._own_id(fid, bytes(msg.data))
            return None
        if fid not in self._rx_ids:  # sorted out by id alone: decoding costs tens of us
            if fid in self._known_ids:
                self.not_for_us += 1
            else:
                self.unknown += 1
            return None
        dec = self.codec.decode(msg)
        if dec.name is None:
            self.unknown += 1
            return None
        sup = self.supervisors[dec.name]
        if dec.reason in ("decode", "range"):  # the frame itself was sound: not an E2E error
            self.rejected[dec.name][dec.reason] += 1
            return None
        status = sup.receive(dec.counter, dec.crc_ok, dec.dlc_ok, now_s)
        if status not in _ACCEPTED:
            # ERROR says crc or dlc; the other statuses are their own reason
            self.rejected[dec.name][dec.reason if status is E2EStatus.ERROR else status.name.lower()] += 1
            return None
        self.received[dec.name] += 1
        self.latest[dec.name] = dec
        return dec

    def _own_id(self, fid: int, data: bytes) -> None:
        sent = self._sent_data[fid]
        try:
            sent.remove(data)  # our own echo (udp_multicast): each send matches one echo
            self.own_echoes += 1
            return
        except ValueError:
            pass
        name = self._names[fid]
        if not self.foreign[name]:
            log(self.name.lower(), f"{name} (0x{fid:03X}) from another sender: a second node sends on this "
                                   "node's id; its frames are counted and ignored")  # fmt: skip
        self.foreign[name] += 1

    def valid(self, message: str, now_s: float) -> bool:
        return self.supervisors[message].usable(now_s)  # fresh and VALID

    # ------------------------------------------------------------------ reporting
    def stats(self) -> dict:
        return {
            "node": self.name,
            "sent": dict(self.sent),
            "announced": dict(self.announced),
            "received": dict(self.received),
            "rejected": {m: dict(r) for m, r in self.rejected.items()},
            "supervision": {m: s.state.name for m, s in self.supervisors.items()},
            "own_echoes_dropped": self.own_echoes,
            "faults_injected": dict(self.faults.counts) if self.faults is not None else {},
            "faults_by_message": dict(getattr(self.faults, "by_message", {})) if self.faults is not None else {},
            "foreign_senders": dict(self.foreign),
            "unknown_ids": self.unknown,
            "not_for_this_node": self.not_for_us,
            "kernel_filter": self.kernel_filtered,
            "error_frames": self.error_frames,
            "tx_retries": self.tx_retries,
            "tx_dropped": dict(self.tx_dropped),
            "saturated": dict(sorted(self.saturated.items())),
        }

    def write_stats(self, folder: Path, extra: dict | None = None) -> Path:
        """nodes/<name>.json, atomically, stamped with the run's id (``run_id``)."""
        from hil.artefacts.folder import write_json

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        return write_json({**self.stats(), **(extra or {})}, folder / f"{self.name.lower()}.json", self.run_id)


def peer_timeout_s(codec: RigCodec, message: str, realtime: bool) -> float:
    """How long a node goes without ``message`` before it treats its sender as gone."""
    return codec.cycle_time_s(message) * (REALTIME_PEER_CYCLES if realtime else LOCKSTEP_PEER_CYCLES)


def log(node: str, text: str) -> None:
    try:
        print(f"[{node}] {text}", file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass  # its log on a full or failing disk: a node in the loop goes on without its log line


def try_realtime_priority(node: str, priority: int, cpu: int | None = None) -> bool:
    """SCHED_FIFO, where permitted (root on Linux), so no ordinary process delays a deadline;
    and, on a machine with two or more CPUs, a CPU of its own (``cpu``, counted from the last),
    so the plant and the controller never queue behind each other. The loops sleep rather than
    spin: a spinning FIFO task runs into the kernel's real-time throttling (50 ms stalls)."""
    try:
        if cpu is not None and (n := os.cpu_count() or 1) >= 2:
            os.sched_setaffinity(0, {n - 1 - cpu})
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return True
    except (PermissionError, OSError, AttributeError):
        log(node, "no real-time scheduling priority (not permitted); deadlines rely on the default scheduler")
        return False
