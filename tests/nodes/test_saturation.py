"""Every send path saturates (issue 22): for every value signal of every message a rig node sends
(PLANT, CTRL, BECU in dbc/aog.dbc), ``Node.send`` on python-can's virtual bus with finite values
drawn across and past the signal's range, +-1e300, NaN and +-inf: no exception, the frame on the
bus decodes (cantools) to the value clamped to the DBC's range, and the node's per-signal counts
are the values that were past it. The expectation is computed here from the DBC's own fields,
not from the rig's clamp."""

from __future__ import annotations

import math
import uuid

import numpy as np
import pytest

from hil.bus.codec import RigCodec
from hil.bus.transport import BusSpec, open_bus
from hil.nodes.node import Node

CODEC = RigCodec()
SEED = 22
FINITE_DRAWS = 12
EXTREMES = (1e300, -1e300, math.nan, math.inf, -math.inf)
SENDERS = ("PLANT", "CTRL", "BECU")


def sent_by(node: str) -> list[str]:
    return [m for m in CODEC.message_names() if node in CODEC.senders(m)]


def expected(sig, v: float) -> tuple[float, bool]:
    """The physical value the frame must carry for ``v``, and whether ``v`` was past the range."""
    lo, hi = sig.minimum, sig.maximum
    inside = lo <= v <= hi
    if not inside:
        v = lo if v < lo else hi if v > hi else min(max(0.0, lo), hi)  # NaN: nearest zero
    scale, offset = sig.conversion.scale, sig.conversion.offset
    return round((v - offset) / scale) * scale + offset, not inside


def in_range_values(name: str) -> dict[str, float]:
    """A frame's other signals: each at the value of its range nearest zero."""
    msg = CODEC.db.get_message_by_name(name)
    return {s: min(max(0.0, msg.get_signal_by_name(s).minimum), msg.get_signal_by_name(s).maximum) for s in CODEC.signal_names(name)}


@pytest.mark.parametrize("sender", SENDERS)
def test_every_signal_a_node_sends_saturates_and_is_counted(sender):
    rng = np.random.default_rng(SEED)
    channel = f"sat-{uuid.uuid4().hex[:8]}"
    tx_bus, rx_bus = open_bus(BusSpec("virtual", channel)), open_bus(BusSpec("virtual", channel))
    try:
        node = Node(sender, tx_bus, CODEC)
        counts: dict[str, int] = {}
        checked = 0
        assert sent_by(sender), f"{sender} sends nothing in the DBC"
        for name in sent_by(sender):
            msg = CODEC.db.get_message_by_name(name)
            for sname in CODEC.signal_names(name):
                sig = msg.get_signal_by_name(sname)
                span = sig.maximum - sig.minimum
                finite = rng.uniform(sig.minimum - span, sig.maximum + span, FINITE_DRAWS)
                for v in [*finite, *EXTREMES]:
                    values = {**in_range_values(name), sname: float(v)}
                    node.send(name, values)  # must not raise
                    frame = rx_bus.recv(timeout=1.0)
                    assert frame is not None, f"{name}.{sname} = {v!r}: no frame on the bus"
                    got = CODEC.decode(frame)
                    assert got.ok and got.name == name, (name, sname, v, got.reason)
                    want, past = expected(sig, float(v))
                    assert got.values[sname] == pytest.approx(want, rel=1e-12, abs=1e-9), (name, sname, v, got.values[sname], want)
                    if past:
                        counts[f"{name}.{sname}"] = counts.get(f"{name}.{sname}", 0) + 1
                    checked += 1
        assert node.stats()["saturated"] == dict(sorted(counts.items())), (node.stats()["saturated"], counts)
        n_signals = sum(len(CODEC.signal_names(m)) for m in sent_by(sender))
        assert checked == n_signals * (FINITE_DRAWS + len(EXTREMES)), checked
        # every extreme is past every range; of the finite draws, about two thirds are
        assert all(c >= len(EXTREMES) for c in counts.values()) and len(counts) == n_signals, counts
    finally:
        tx_bus.shutdown()
        rx_bus.shutdown()
