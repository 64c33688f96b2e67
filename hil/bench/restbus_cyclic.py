"""The baseline of ``hil bench --restbus``: the same restbus messages sent by python-can's own
cyclic tasks (``bus.send_periodic`` with a ``modifier_callback`` that counts and signs each frame
through the codec, as the restbus node does), received on a second bus of the same kind, for the
same duration. On udp_multicast that is python-can's thread-based task; on SocketCAN a
modifier callback takes it off the kernel's broadcast manager to a thread as well.

Run as ``python -m hil.bench.restbus_cyclic MAP DURATION BUS`` inside a private network
namespace (``hil.bench.restbus`` makes one), it prints one JSON line: per message its cycle,
frames and the period percentiles between them.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np


def measure(signal_map: str, duration_s: float, bus_text: str) -> dict:
    from hil.bus.codec import load_codec
    from hil.bus.transport import open_bus, parse_bus_spec

    codec = load_codec(None, signal_map)
    sent = [r for r in codec.restbus if r.cyclic]  # what a cyclic task can send
    ids = {codec.frame_id(r.name): r.name for r in sent}
    stamps: dict[str, list[float]] = {r.name: [] for r in sent}
    with open_bus(parse_bus_spec(bus_text)) as tx, open_bus(parse_bus_spec(bus_text)) as rx:
        tasks = []
        for r in sent:
            counter = [0]

            def sign(msg, r=r, counter=counter):  # each frame its next counter and its CRC, as the node's
                counter[0] += 1
                msg.data[:] = codec.encode(r.name, dict(r.values), counter[0] & 0xF).data

            tasks.append(tx.send_periodic(codec.encode(r.name, dict(r.values), 0), r.cycle_s, modifier_callback=sign))
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            m = rx.recv(0.05)
            if m is not None and m.arbitration_id in ids:
                stamps[ids[m.arbitration_id]].append(m.timestamp)
        for task in tasks:
            task.stop()
    out = {}
    for r in sent:
        periods = np.diff(np.array(stamps[r.name])) * 1e3
        out[r.name] = {"cycle_ms": r.cycle_s * 1e3, "frames": len(stamps[r.name]),
                       **({k: float(np.percentile(periods, q)) for k, q in (("p50_ms", 50), ("p99_ms", 99), ("max_ms", 100))}
                          if periods.size else {})}  # fmt: skip
    return {"messages": out}


if __name__ == "__main__":
    print(json.dumps(measure(sys.argv[1], float(sys.argv[2]), sys.argv[3])), flush=True)
