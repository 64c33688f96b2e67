"""What every bus node shares: sending with counter and CRC, receiving through E2E supervision,
dropping its own echoes, counting everything, and stopping cleanly on SIGINT/SIGTERM.

A corrupt, late, repeated or unknown frame never raises here: it is counted by reason and the
node carries on. A node acts on a message only while its supervision is VALID (``valid``).
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from collections import defaultdict
from pathlib import Path

import can

from hil.bus.codec import Decoded, RigCodec
from hil.errors import ConfigError
from hil.bus.e2e import E2EStatus, MessageSupervisor, SupervisionConfig

_ACCEPTED = (E2EStatus.OK, E2EStatus.OK_SOME_LOST)
LOCKSTEP_PEER_TIMEOUT_S = 10.0  # wall time a lockstep node waits for its peers before giving up


class Node:
    def __init__(self, name: str, bus: can.BusABC, codec: RigCodec, config: SupervisionConfig = SupervisionConfig(),
                 *, sends: tuple[str, ...] = (), receives: tuple[str, ...] = ()):  # fmt: skip
        self.name = name
        self.bus = bus
        self.codec = codec
        self.tx = [m for m in codec.message_names() if name in codec.senders(m)]
        self.rx = [m for m in codec.message_names() if name in codec.receivers(m)]
        for role, needed, have in (("senders", sends, self.tx), ("receivers", receives, self.rx)):
            for m in needed:
                if m not in have:
                    raise ConfigError("DBC", f"{m} {role}", f"{name} among them", ", ".join(sorted(getattr(codec, role)(m))) if m in codec.message_names() else "no such message")
        self._tx_ids = {codec.frame_id(m) for m in self.tx}
        self._rx_ids = {codec.frame_id(m) for m in self.rx}
        self._known_ids = {codec.frame_id(m) for m in codec.message_names()}
        self.supervisors = {m: MessageSupervisor(codec.cycle_time_s(m), config) for m in self.rx}
        self.latest: dict[str, Decoded] = {}
        self._counter = {m: 0 for m in self.tx}
        self.sent: dict[str, int] = defaultdict(int)
        self.received: dict[str, int] = defaultdict(int)
        self.rejected: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
        self.own_echoes = 0
        self.unknown = 0
        self.not_for_us = 0
        self.stopping = False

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
        print("READY", flush=True)

    # ------------------------------------------------------------------ sending
    def send(self, message: str, values: dict, counter: int | None = None) -> can.Message:
        if counter is None:
            counter = self._counter[message]
            self._counter[message] = (counter + 1) & 0xF
        msg = self.codec.encode(message, values, counter)
        self.bus.send(msg)
        self.sent[message] += 1
        return msg

    # ------------------------------------------------------------------ receiving
    def poll(self, timeout_s: float, now_s: float | None = None) -> Decoded | None:
        """One frame if it is one this node takes and it passed the frame's E2E checks, else
        None. ``now_s`` is the supervision time: simulated time in lockstep; None in real
        time, for the wall clock read when the frame arrived. Whether the message's
        supervision is VALID is the caller's to ask (``valid``): a lockstep node must see the
        frame of its period even while supervision is INVALID, to answer it safely."""
        msg = self.bus.recv(timeout_s)
        if msg is None:
            return None
        if now_s is None:
            now_s = time.monotonic()
        fid = msg.arbitration_id
        if fid in self._tx_ids:
            self.own_echoes += 1  # udp_multicast echoes a sender's own frames
            return None
        if fid not in self._rx_ids:  # sorted out by id alone: decoding costs tens of us
            if fid in self._known_ids and not msg.is_extended_id:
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

    def valid(self, message: str, now_s: float) -> bool:
        return self.supervisors[message].usable(now_s)  # fresh and VALID

    # ------------------------------------------------------------------ reporting
    def stats(self) -> dict:
        return {
            "node": self.name,
            "sent": dict(self.sent),
            "received": dict(self.received),
            "rejected": {m: dict(r) for m, r in self.rejected.items()},
            "supervision": {m: s.state.name for m, s in self.supervisors.items()},
            "own_echoes_dropped": self.own_echoes,
            "unknown_ids": self.unknown,
            "not_for_this_node": self.not_for_us,
        }

    def write_stats(self, folder: Path, extra: dict | None = None) -> Path:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{self.name.lower()}.json"
        path.write_text(json.dumps({**self.stats(), **(extra or {})}, indent=2) + "\n")
        return path


def log(node: str, text: str) -> None:
    print(f"[{node}] {text}", file=sys.stderr, flush=True)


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
