"""SocketCAN socket options, in this process on the kernel's vcan0: receive filters (python-can's
through ``open_bus``, and the node's own), error frames, and a full transmit queue (ENOBUFS).

Measured on Debian's 6.1 kernel in the VM, and why the queue is provoked as it is: vcan0 gets
the ``noqueue`` qdisc, so a frame goes straight to the driver, which never stops its queue;
``ip link set vcan0 txqueuelen 1`` changes nothing (20,000 back-to-back sends, no error), nor
does ``pfifo limit 1`` (the empty queue is bypassed). A token bucket slower than the sender
(``tbf``) fills its queue and the kernel answers ENOBUFS until tokens come back: a bus slower
than its node, as a loaded 500 kbit/s bus is. ``pfifo limit 0`` refuses every frame.
"""

from __future__ import annotations

import socket
import subprocess
import time

import can
import pytest

from hil.bus.codec import RigCodec
from hil.bus.signals import brake_status_frame
from hil.bus.sockopts import complement_filters
from hil.bus.transport import CAN_EFF_FLAG, id_filters, kernel_filters, open_bus
from hil.nodes.node import ENOBUFS_RETRIES
from hil.nodes.node import Node
from plant.ecu_model import BrakeStatus, EcuFault
from tests.vcan.peers import CHANNEL, PYTHONCAN_OPTIONS, SPEC, cansend, e2e_fields, fault_frames, load_dbc, with_good_crc

pytestmark = pytest.mark.vcan

IDLE = BrakeStatus(0.0, 0.0, False, False, EcuFault.NONE)
FIELDS = e2e_fields(load_dbc())


def drain(bus: can.BusABC, quiet_s: float = 1.0) -> list[can.Message]:
    out = []
    while (msg := bus.recv(quiet_s)) is not None:
        out.append(msg)
    return out


def tc(*args: str) -> None:
    p = subprocess.run(["tc", *args], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, f"tc {' '.join(args)}: {p.stderr}"


@pytest.fixture
def qdisc():
    """Whatever root qdisc the test puts on vcan0, removed again (back to noqueue)."""
    yield lambda *spec: tc("qdisc", "replace", "dev", CHANNEL, "root", *spec)
    subprocess.run(["tc", "qdisc", "del", "dev", CHANNEL, "root"], capture_output=True, timeout=60)


def test_open_bus_filters_in_the_kernel_and_error_frames_pass(tmp_path):
    ids = [0x110, 0x140]
    with open_bus(SPEC, can_filters=id_filters(ids)) as rx, open_bus(SPEC) as tx:
        # python-can adds CAN_EFF_FLAG to the mask when "extended" is given: standard ids only
        assert kernel_filters(rx) == [(i, 0x7FF | CAN_EFF_FLAG) for i in ids], kernel_filters(rx)
        # the kernel's own list of receivers: the filters sit there, not in Python
        with open("/proc/net/can/rcvlist_fil") as fh:
            rows = [line.split() for line in fh if CHANNEL in line]
        for i in ids:
            assert any(f"{i:03x}" in row and "800007ff" in row for row in rows), rows
        for fid, ext in ((0x110, False), (0x110, True), (0x120, False), (0x140, False), (0x555, False)):
            tx.send(can.Message(arbitration_id=fid, is_extended_id=ext, data=bytes([fid & 0xFF])))
        cansend(ERROR_FRAME)
        got = [(m.arbitration_id, m.is_extended_id, m.is_error_frame) for m in drain(rx)]
    assert got == [(0x110, False, False), (0x140, False, False), (0x80, False, True)], got


ERROR_FRAME = "20000080#0000000000000000"


def test_the_node_filter_passes_exactly_what_it_should():
    """The complement cover, against its definition, for every standard id and frame kind."""
    eff, rtr = socket.CAN_EFF_FLAG, socket.CAN_RTR_FLAG
    for drop in ([0x120, 0x130, 0x210, 0x230], [0x000], [0x7FF], list(range(0, 0x800, 7))):
        filters = complement_filters(drop)
        passes = lambda can_id, filters=filters: any(can_id & m == i & m for i, m in filters)  # noqa: E731 (the kernel's test)
        wrong = [fid for fid in range(0x800) if passes(fid) == (fid in drop) or not passes(fid | rtr)]
        wrong += [fid for fid in (0x0, 0x120, 0x12345, 0x1FFFFFFF) if not passes(fid | eff) or not passes(fid | eff | rtr)]
        assert not wrong, f"dropping {len(drop)} ids, {len(filters)} filters: wrong for {wrong[:5]}"


def test_a_node_socket_drops_other_nodes_messages_in_the_kernel():
    """The brake ECU's node, as `hil brake-ecu` builds it, on vcan0; another socket sends one
    frame of every DBC id, an unknown id, and an error frame. Only what the ECU reads, sends
    (a foreign sender on its id) or does not know (counted) comes through."""
    codec = RigCodec()
    with open_bus(SPEC) as bus, open_bus(SPEC) as other:
        node = Node("BECU", bus, codec)
        assert node.kernel_filtered, "no kernel filter set on a SocketCAN socket"
        for fid, f in FIELDS.items():
            other.send(can.Message(arbitration_id=fid, is_extended_id=False, data=with_good_crc(f, bytes(7))))
        other.send(can.Message(arbitration_id=0x555, is_extended_id=False, data=b"\x01"))
        cansend(ERROR_FRAME)
        deadline = time.monotonic() + 30
        seen = 0
        while time.monotonic() < deadline:
            node.poll(1.0, now_s=0.0)
            st = node.stats()
            total = sum(st["received"].values()) + sum(sum(r.values()) for r in st["rejected"].values())
            total += sum(st["foreign_senders"].values()) + st["unknown_ids"] + st["error_frames"] + st["not_for_this_node"]
            if total == seen and total > 0:
                break  # a second of nothing new
            seen = total
    st = node.stats()
    taken = {m: st["received"].get(m, 0) + sum(st["rejected"].get(m, {}).values()) for m in node.rx}
    assert taken == {m: 1 for m in node.rx}, f"frames of the ECU's messages taken or rejected: {taken}"
    assert st["foreign_senders"] == {"BRAKE_STATUS": 1}, st["foreign_senders"]
    assert (st["unknown_ids"], st["error_frames"], st["not_for_this_node"]) == (1, 1, 0), \
        f"unknown {st['unknown_ids']}, error frames {st['error_frames']}, sorted out by the node {st['not_for_this_node']}"  # fmt: skip


def test_a_repeated_counter_from_cansend_is_rejected_as_repeated():
    """The controller's node, on vcan0; cansend sends a sound BRAKE_STATUS twice (as a stuck
    sender would): the first is taken, the second rejected as a repeated counter."""
    frame = fault_frames(load_dbc(), repeated=True)["repeated"]
    with open_bus(SPEC) as bus:
        node = Node("CTRL", bus, RigCodec())
        for _ in range(2):
            cansend(frame)
        for _ in range(4):  # two frames, then two seconds of nothing
            node.poll(1.0, now_s=0.0)
        st = node.stats()
    assert st["received"] == {"BRAKE_STATUS": 1} and st["rejected"] == {"BRAKE_STATUS": {"repeated": 1}}, \
        f"received {st['received']}, rejected {st['rejected']}"  # fmt: skip


def test_enobufs_is_retried_counted_and_never_raised(qdisc):
    codec = RigCodec()
    n = 300
    # 20 kbit/s: a frame's slot every ~6.5 ms, so even Python in the VM (30 times slower than the
    # host, slower still on a loaded one) outruns the bucket, while one slot frees well inside
    # the node's retry window (20 x 0.5 ms): retried, never given up
    qdisc("tbf", "rate", "20kbit", "burst", "160", "limit", "64")
    with open_bus(SPEC) as bus, open_bus(SPEC) as listener:
        node = Node("BECU", bus, codec)
        for _ in range(n):
            node.send("BRAKE_STATUS", brake_status_frame(IDLE))
        st = node.stats()
        heard = [m for m in drain(listener) if m.arbitration_id == codec.frame_id("BRAKE_STATUS")]
    sent, dropped = st["sent"].get("BRAKE_STATUS", 0), st["tx_dropped"].get("BRAKE_STATUS", 0)
    assert st["tx_retries"] > 0, f"{n} sends through a 20 kbit/s bucket never met ENOBUFS: {st}"
    assert sent + dropped == n and sent == len(heard), f"sent {sent}, dropped {dropped}, heard {len(heard)} of {n}"
    assert dropped == 0, f"{dropped} frames given up after {ENOBUFS_RETRIES} retries although the bucket refills"

    # a queue that takes nothing: every frame is retried, then given up, counted, not raised
    qdisc("pfifo", "limit", "0")
    with open_bus(SPEC) as bus, open_bus(SPEC) as listener:
        node = Node("BECU", bus, codec)
        for _ in range(5):
            node.send("BRAKE_STATUS", brake_status_frame(IDLE))
        st = node.stats()
        heard = drain(listener, 0.5)
    assert st["tx_dropped"] == {"BRAKE_STATUS": 5} and st["tx_retries"] == 5 * ENOBUFS_RETRIES, st
    assert not st["sent"] and not heard, (st["sent"], len(heard))


def test_hil_check_opens_vcan0_by_pythoncans_own_options(tmp_path, capsys):
    """``hil check -i socketcan -c vcan0 -b 500000``, python-can's own bus options, called in this
    process (a process of its own costs a minute of the guest's CPU; hil record's are the
    lockstep run's BLF recorder, tests/vcan/conftest.py), while a bus of this test's own sends
    BRAKE_STATUS on vcan0 every 10 ms until the check is done. A 3 s window, of which 0.2 s
    gives the 20 frames: on a busy host (tried: the VM beside the real-time pass) the guest may
    be left without CPU for a second or two."""
    import json
    import threading

    import hil.commands.check  # noqa: F401 - imported before the window: in the guest an import takes seconds
    from hil.cli import main

    codec = RigCodec()
    done = threading.Event()

    def send():
        with open_bus(SPEC) as bus:
            k = 0
            while not done.is_set():
                bus.send(codec.encode("BRAKE_STATUS", brake_status_frame(BrakeStatus(1000.0, 1000.0, False, False, EcuFault.NONE)), k & 0xF))
                k += 1
                time.sleep(0.01)

    sender = threading.Thread(target=send)
    sender.start()
    try:
        main(["check", *PYTHONCAN_OPTIONS, "--messages", "BRAKE_STATUS", "--duration", "3", "--json", str(tmp_path / "c.json")])
    finally:
        done.set()
        sender.join()
    said = capsys.readouterr().out
    assert "socketcan:vcan0,bitrate=500000, 3 s" in said, said[-800:]
    got = json.loads((tmp_path / "c.json").read_text())["messages"]["BRAKE_STATUS"]
    assert got["frames"] >= 20 and got["crc_errors"] == 0 and got["counter_errors"] == 0, got
