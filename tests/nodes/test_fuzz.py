"""Fuzzing every receive path: ``Node.poll`` of PLANT, CTRL and BECU on python-can's virtual bus,
the recorder's end condition (``RunEnded``) and ``RigCodec.decode``, with arbitrary frames (ids
of the DBC and random ones, any length 0-8, extended, remote and error flags, a DLC that
disagrees with the data) and with sound frames that have one field wrong (CRC, payload, counter,
DLC, a value out of range under a good CRC, an enum nobody defined).

Each frame is judged by an oracle written apart from the code under test: cantools on the DBC
file itself for layout and ranges, crccheck's CRC-8 SAE J1850 for the CRC, its own model of each
node's last counter. Every frame must be counted by each node exactly once, under the reason the
oracle gives; no exception may escape; and no frame the oracle calls corrupt may be returned or
end up in ``node.latest``.

Reproducible: ``HIL_FUZZ_SEED`` (default 20190105) seeds both runs, ``HIL_FUZZ_EXAMPLES``
(default 250) sets hypothesis' examples, ``HIL_FUZZ_FRAMES`` (default 100000) the frames of the
deterministic run.
"""

from __future__ import annotations

import math
import os
import time
import uuid
from collections import Counter

import can
import cantools
import numpy as np
import pytest
from crccheck.crc import Crc8SaeJ1850
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from hil.bus.codec import RigCodec
from hil.bus.dbc import DEFAULT_DBC
from hil.bus.transport import BusSpec, open_bus
from hil.nodes.node import Node
from hil.nodes.recorder import RunEnded

SEED = int(os.environ.get("HIL_FUZZ_SEED", "20190105"))
EXAMPLES = int(os.environ.get("HIL_FUZZ_EXAMPLES", "250"))
FRAMES = int(os.environ.get("HIL_FUZZ_FRAMES", "100000"))
NODES = ("PLANT", "CTRL", "BECU")

CODEC = RigCodec()
# The oracle's own view of the ICD, straight from the file (not through hil.bus)
DB = cantools.database.load_file(DEFAULT_DBC, database_format="dbc")
BY_ID = {m.frame_id: m for m in DB.messages}
IDS = sorted(BY_ID)
PLANT_STATUS_ID = DB.get_message_by_name("PLANT_STATUS").frame_id


def _prefix(name: str) -> str:
    return "".join(p.capitalize() for p in name.split("_"))


def _raw_limits(sig) -> tuple[int, int]:
    return (-(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1) if sig.is_signed else (0, (1 << sig.length) - 1)


class Layout:
    """Per message, from cantools alone: value signals, their in-range raw span, the E2E fields."""

    def __init__(self, msg):
        self.msg = msg
        self.name = msg.name
        self.counter, self.crc = _prefix(msg.name) + "Counter", _prefix(msg.name) + "Crc"
        self.data_id = int(msg.dbc.attributes["E2EDataId"].value)
        self.values = [s for s in msg.signals if s.name not in (self.counter, self.crc)]
        self.span = {}  # raw values whose physical value is in [minimum, maximum]
        self.outside = {}  # raw values the bits hold but the range does not
        for s in self.values:
            lo, hi = _raw_limits(s)
            rmin = math.ceil((s.minimum - s.offset) / s.scale - 1e-9)
            rmax = math.floor((s.maximum - s.offset) / s.scale + 1e-9)
            self.span[s.name] = (max(lo, rmin), min(hi, rmax))
            self.outside[s.name] = [r for r in (lo, rmin - 1, rmax + 1, hi) if lo <= r <= hi and not rmin <= r <= rmax]

    def frame(self, raw: dict, counter: int, crc_ok: bool = True) -> bytes:
        data = bytearray(self.msg.encode({**raw, self.counter: counter & 0xF, self.crc: 0}, scaling=False, strict=False))
        data[7] = Crc8SaeJ1850.calc(bytes([self.data_id & 0xFF, self.data_id >> 8]) + bytes(data[:7]))
        if not crc_ok:
            data[7] ^= 0x5A
        return bytes(data)


LAYOUTS = {m.frame_id: Layout(m) for m in DB.messages}
OUT_OF_RANGE = [(fid, s) for fid, lay in LAYOUTS.items() for s in lay.values if lay.outside[s.name]]
ENUMS = [(fid, s) for fid, s in OUT_OF_RANGE if s.choices]  # Phase, Mode, Fault: values nobody defined


def verdict(msg: can.Message) -> tuple[str | None, str | None, dict | None, int | None]:
    """(message name or None, codec reason or None, decoded values if sound, counter)."""
    lay = None if (msg.is_extended_id or msg.is_error_frame) else LAYOUTS.get(msg.arbitration_id)
    if lay is None:
        return None, "unknown_id", None, None
    data = bytes(msg.data)
    if msg.is_remote_frame or msg.dlc != 8 or len(data) != 8:
        return lay.name, "dlc", None, None
    if data[7] != Crc8SaeJ1850.calc(bytes([lay.data_id & 0xFF, lay.data_id >> 8]) + data[:7]):
        return lay.name, "crc", None, None
    counter = data[6] & 0x0F
    try:
        values = lay.msg.decode(data, decode_choices=False, scaling=True)
    except Exception:  # noqa: BLE001 - the oracle's verdict, not an escape
        return lay.name, "decode", None, counter
    for s in lay.values:
        tol = abs(s.scale) * 1e-6
        if not s.minimum - tol <= values[s.name] <= s.maximum + tol:
            return lay.name, "range", None, counter
    return lay.name, None, {s.name: values[s.name] for s in lay.values}, counter


class Rig:
    """The three nodes on one virtual channel, a sender beside them, and the oracle's counters."""

    def __init__(self):
        channel = f"fuzz-{uuid.uuid4().hex[:8]}"
        self.buses = [open_bus(BusSpec("virtual", channel)) for _ in range(len(NODES) + 1)]
        self.tx = self.buses[0]
        self.nodes = [Node(n, b, CODEC) for n, b in zip(NODES, self.buses[1:], strict=True)]
        self.last_counter = {n: {} for n in NODES}
        self.end = RunEnded(CODEC)
        self.t = 0.0
        self.outcomes = Counter()

    def close(self):
        for b in self.buses:
            b.shutdown()

    def feed(self, msg: can.Message) -> None:
        name, reason, values, counter = verdict(msg)
        dec = CODEC.decode(msg)  # must never raise
        assert dec.reason == reason, f"decode said {dec.reason!r}, the oracle {reason!r}: {msg}"
        assert dec.ok == (reason is None) and (dec.values == values if reason is None else dec.values == {}), (dec, values)
        ended = self.end(msg)  # the recorder's end condition, also never raising
        want_end = reason is None and name == "PLANT_STATUS" and values["Phase"] >= 2
        assert ended == want_end, f"RunEnded {ended}, the oracle {want_end}: {msg}"
        self.tx.send(msg)
        self.t += 0.001  # inside every message's allowed age: sequence, not age, is under test
        for node in self.nodes:
            self._poll(node, msg, name, reason, values, counter)

    def _poll(self, node: Node, msg, name, reason, values, counter) -> None:
        before, latest = tally(node), dict(node.latest)
        got = node.poll(1.0, now_s=self.t)
        after = tally(node)
        changed = {k: after[k] - before.get(k, 0) for k in after if after[k] != before.get(k, 0)}
        want = self._expected(node, msg, name, reason, counter)
        self.outcomes[want] += 1
        assert changed == {want: 1}, f"{node.name}: counted {changed}, the oracle says {want!r} for {msg}"
        if want[1] == "received":
            assert got is not None and got.values == values and node.latest[name] is got, (node.name, got, values)
        else:
            assert got is None, f"{node.name} returned a frame the oracle rejects ({want}): {got}"
            assert node.latest == latest, f"{node.name}: a rejected frame reached node.latest ({want}): {msg}"

    def _expected(self, node: Node, msg, name, reason, counter) -> tuple[str, str]:
        """What ``Node.poll`` must count: its documented order of checks, on the oracle's verdict."""
        if msg.is_error_frame:
            return ("bus", "error_frames")
        fid = msg.arbitration_id
        own = {CODEC.frame_id(m) for m in node.tx}
        rx = {CODEC.frame_id(m) for m in node.rx}
        if not msg.is_extended_id and fid in own:
            return ("bus", "own_id")  # never sent by this node: a foreign sender on its id
        if msg.is_extended_id or fid not in rx:
            return ("bus", "not_for_us" if not msg.is_extended_id and fid in BY_ID else "unknown")
        if reason is not None:
            return (name, reason)  # dlc, crc (E2E errors); decode, range (sound frames, bad values)
        last = self.last_counter[node.name].get(name)
        self.last_counter[node.name][name] = counter  # every sound frame resynchronises
        if last is None:
            return (name, "received")
        delta = (counter - last) % 16
        return (name, "repeated" if delta == 0 else "received" if delta <= 2 else "wrong_sequence")


def tally(node: Node) -> dict:
    t = {("bus", "error_frames"): node.error_frames, ("bus", "unknown"): node.unknown,
         ("bus", "not_for_us"): node.not_for_us, ("bus", "own_id"): node.own_echoes + sum(node.foreign.values())}  # fmt: skip
    for m, reasons in node.rejected.items():
        for reason, n in reasons.items():
            t[(m, reason)] = n
    for m, n in node.received.items():
        t[(m, "received")] = n
    return t


# --------------------------------------------------------------------------------- hypothesis


@st.composite
def arbitrary_frames(draw) -> can.Message:
    extended = draw(st.booleans())
    fid = draw(st.sampled_from(IDS) | st.integers(0, 0x1FFFFFFF if extended else 0x7FF))
    data = draw(st.binary(min_size=0, max_size=8))
    dlc = draw(st.sampled_from([len(data), len(data), draw(st.integers(0, 8))]))
    return can.Message(arbitration_id=fid, is_extended_id=extended, data=data, dlc=dlc,
                       is_remote_frame=draw(st.booleans()), is_error_frame=draw(st.booleans()))  # fmt: skip


@st.composite
def sound_frames(draw, fid=None) -> tuple[Layout, dict]:
    lay = LAYOUTS[draw(st.sampled_from(IDS)) if fid is None else fid]
    raw = {s.name: draw(st.integers(*lay.span[s.name])) for s in lay.values}
    return lay, raw


@st.composite
def one_field_wrong(draw) -> can.Message:
    kind = draw(st.sampled_from(["sound", "crc", "payload", "counter", "dlc", "remote", "extended", "range", "enum"]))
    counter = draw(st.integers(0, 15))
    if kind in ("range", "enum"):
        fid, sig = draw(st.sampled_from(ENUMS if kind == "enum" else OUT_OF_RANGE))
        lay, raw = draw(sound_frames(fid))
        raw[sig.name] = draw(st.sampled_from(lay.outside[sig.name]))  # under a good CRC
        data = lay.frame(raw, counter)
    else:
        lay, raw = draw(sound_frames())
        data = bytearray(lay.frame(raw, counter, crc_ok=kind != "crc"))
        if kind == "payload":  # one bit flipped after the CRC was made
            bit = draw(st.integers(0, 55))
            data[bit // 8] ^= 1 << (bit % 8)
        elif kind == "counter":  # a jump, a repeat or a step, the CRC made over it
            data = bytearray(lay.frame(raw, counter + draw(st.sampled_from([0, 3, 7, 15]))))
        elif kind == "dlc":
            data = data[: draw(st.integers(0, 7))]
        data = bytes(data)
    return can.Message(arbitration_id=lay.msg.frame_id, data=data, is_extended_id=kind == "extended",
                       is_remote_frame=kind == "remote")  # fmt: skip


@st.composite
def runs(draw) -> list[can.Message]:
    """A stream: a counter-ordered run of sound frames with arbitrary and one-wrong frames mixed in."""
    out, counters = [], {}
    for _ in range(draw(st.integers(1, 40))):
        pick = draw(st.integers(0, 2))
        if pick == 0:
            lay, raw = draw(sound_frames())
            k = counters[lay.name] = (counters.get(lay.name, -1) + 1) % 16
            out.append(can.Message(arbitration_id=lay.msg.frame_id, data=lay.frame(raw, k), is_extended_id=False))
        else:
            out.append(draw(one_field_wrong() if pick == 1 else arbitrary_frames()))
    return out


@seed(SEED)
@settings(max_examples=EXAMPLES, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(runs())
def test_every_receive_path_survives_and_rejects_every_corrupt_frame(frames):
    rig = Rig()
    try:
        for msg in frames:
            rig.feed(msg)
    finally:
        rig.close()


# ------------------------------------------------------------------------ deterministic run


def _random_frame(rng: np.random.Generator, counters: dict) -> can.Message:
    """One frame of the mix: a third sound (counter in order), a third one field wrong, a third
    arbitrary bytes."""
    kind = rng.integers(0, 9)
    fid = IDS[rng.integers(0, len(IDS))]
    lay = LAYOUTS[fid]
    if kind < 6:
        raw = {s.name: int(rng.integers(lo, hi + 1)) for s in lay.values for lo, hi in [lay.span[s.name]]}
        k = counters[fid] = (counters.get(fid, -1) + 1) % 16
        if kind == 3:  # a value out of range under a good CRC
            f2, sig = OUT_OF_RANGE[rng.integers(0, len(OUT_OF_RANGE))]
            lay = LAYOUTS[f2]
            raw = {s.name: int(rng.integers(lo, hi + 1)) for s in lay.values for lo, hi in [lay.span[s.name]]}
            raw[sig.name] = lay.outside[sig.name][rng.integers(0, len(lay.outside[sig.name]))]
        data = bytearray(lay.frame(raw, int(k + (rng.integers(2, 15) if kind == 4 else 0)), crc_ok=kind != 5))
        if kind == 2:
            data = data[: rng.integers(0, 8)]
        return can.Message(arbitration_id=lay.msg.frame_id, data=bytes(data), is_extended_id=False)
    n = int(rng.integers(0, 9))
    ext = bool(rng.integers(0, 8) == 0)
    return can.Message(
        arbitration_id=fid if kind == 6 else int(rng.integers(0, 0x1FFFFFFF if ext else 0x7FF)),
        data=rng.bytes(n), is_extended_id=ext, dlc=n if rng.integers(0, 8) else int(rng.integers(0, 9)),
        is_remote_frame=bool(rng.integers(0, 10) == 0), is_error_frame=bool(rng.integers(0, 20) == 0),
    )  # fmt: skip


@pytest.mark.slow
def test_100k_random_frames_through_every_receive_path():
    rng = np.random.default_rng(SEED)
    rig, counters = Rig(), {}
    t0 = time.perf_counter()
    try:
        for _ in range(FRAMES):
            rig.feed(_random_frame(rng, counters))
    finally:
        rig.close()
    seconds = time.perf_counter() - t0
    seen = {reason for (_, reason) in rig.outcomes}
    # the mix must have reached every verdict, or the run proves less than it claims
    wanted = {"received", "crc", "dlc", "range", "repeated", "wrong_sequence", "unknown", "not_for_us", "own_id", "error_frames"}
    assert wanted <= seen, f"verdicts never reached: {wanted - seen}; seen {dict(rig.outcomes)}"
    print(f"{FRAMES} frames x {len(NODES)} nodes in {seconds:.1f} s (seed {SEED}): {dict(sorted(rig.outcomes.items()))}")
