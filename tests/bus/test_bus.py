"""Bus specs, opening rules, and real processes on udp_multicast in a private network namespace.

Run as a script, this file is also the program those processes run (roles at the bottom), so
the namespace tests need no helper files.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
import uuid

import can
import pytest

import hil.bus.transport
from hil.bus.netns import in_private_netns, reexec_in_private_netns, run_in_private_netns, setup_loopback_multicast
from hil.bus.transport import DEFAULT_GROUP, RCVBUF_BYTES, BusSpec, describe, open_bus, parse_bus_spec
from hil.errors import BusError, ConfigError

BURST = 5000
DATA_ID = 0x110


@pytest.mark.parametrize(
    "text, interface, channel",
    [
        ("socketcan:vcan0", "socketcan", "vcan0"),
        ("socketcan:can0", "socketcan", "can0"),
        ("udp_multicast", "udp_multicast", DEFAULT_GROUP),
        ("udp_multicast:239.1.2.3", "udp_multicast", "239.1.2.3"),
        (" virtual:rig ", "virtual", "rig"),
    ],
)
def test_every_spec_form_parses_and_round_trips(text, interface, channel):
    spec = parse_bus_spec(text)
    assert spec == BusSpec(interface, channel)
    assert parse_bus_spec(str(spec)) == spec
    assert str(spec) in describe(spec)


def test_default_group_is_python_can_ipv4_group():
    assert DEFAULT_GROUP == "239.74.163.2" == can.interfaces.udp_multicast.UdpMulticastBus.DEFAULT_GROUP_IPv4


@pytest.mark.parametrize("flags, names, expected", [
    ("0x1003\n", ["lo", "vcan0"], "socketcan:vcan0"),   # up
    ("0x1002\n", ["lo", "vcan0"], f"udp_multicast:{DEFAULT_GROUP}"),  # down
    (None, ["lo"], f"udp_multicast:{DEFAULT_GROUP}"),  # absent
    ("0x1003\n", ["lo"], f"udp_multicast:{DEFAULT_GROUP}"),  # sysfs of another namespace
])  # fmt: skip
def test_auto_picks_vcan0_only_when_it_is_here_and_up(tmp_path, monkeypatch, flags, names, expected):
    if flags is not None:
        (tmp_path / "vcan0").mkdir()
        (tmp_path / "vcan0" / "flags").write_text(flags)
    monkeypatch.setattr(hil.bus.transport, "SYS_CLASS_NET", tmp_path)
    monkeypatch.setattr(hil.bus.transport, "interfaces", lambda: names)
    assert str(parse_bus_spec("auto")) == expected


@pytest.mark.parametrize("text", [
    "", "can0", "vcan0", "socketcan", "socketcan:", "socketcan:has space", "socketcan:a/b",
    "socketcan:sixteen_chars_xx", "udp_multicast:", "udp_multicast:10.0.0.1", "udp_multicast:ff15::1",
    "udp_multicast:nope", "virtual:", "virtual:a b", "auto:vcan0", "pcan:", "nonesuch:COM1", "context:",
])  # fmt: skip
def test_bad_specs_are_config_errors_naming_the_spec(text):
    with pytest.raises(ConfigError) as info:
        parse_bus_spec(text, source="scenario.toml", key="rig.bus")
    message = str(info.value)
    assert message.startswith("scenario.toml: rig.bus: expected ") and repr(text) in message, message
    assert "\n" not in message
    if not text.startswith("udp_multicast"):
        assert all(form in message for form in ("socketcan:CHANNEL", "udp_multicast", "virtual:NAME", "auto"))


@pytest.fixture
def no_sockets(monkeypatch):
    """Fail the test if anything tries to make a socket or a python-can bus."""
    made = []

    def tripwire(*args, **kwargs):
        made.append(args)
        raise AssertionError(f"a socket or bus was made: {args} {kwargs}")

    monkeypatch.setattr(socket, "socket", tripwire)
    monkeypatch.setattr(can, "Bus", tripwire)
    return made


def test_udp_multicast_is_refused_in_the_host_namespace_before_any_socket(no_sockets):
    if in_private_netns():
        pytest.skip("this test must run where other interfaces than lo exist")
    with pytest.raises(BusError, match="private network namespace") as info:
        open_bus(parse_bus_spec("udp_multicast"))
    assert str(DEFAULT_GROUP) in str(info.value) and no_sockets == []


def test_udp_multicast_refuses_receive_own_messages_before_any_socket(no_sockets):
    with pytest.raises(BusError, match="echoes every frame"):
        open_bus(parse_bus_spec("udp_multicast"), receive_own_messages=True)
    assert no_sockets == []


def test_in_private_netns_means_lo_alone(monkeypatch):
    monkeypatch.setattr(socket, "if_nameindex", lambda: [(1, "lo")])
    assert in_private_netns()
    monkeypatch.setattr(socket, "if_nameindex", lambda: [(1, "lo"), (2, "eth0")])
    assert not in_private_netns()


def test_setup_loopback_multicast_never_touches_host_interfaces(monkeypatch):
    monkeypatch.setattr(socket, "if_nameindex", lambda: [(1, "lo"), (2, "eth0")])
    ran = []
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: ran.append(a))
    with pytest.raises(BusError, match="eth0"):
        setup_loopback_multicast()
    assert ran == []


def test_socketcan_open_failure_names_the_spec():
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
        pytest.skip("this kernel has CAN")
    except OSError:
        pass
    with pytest.raises(BusError, match=r"^socketcan:vcan0: could not open"):
        open_bus(parse_bus_spec("socketcan:vcan0"))


def test_a_moved_python_can_socket_is_named_not_ignored():
    with pytest.raises(BusError, match=r"expected a socket at bus\._multicast\._socket"):
        hil.bus.transport._raise_receive_buffer(object(), parse_bus_spec("udp_multicast"))


def test_virtual_round_trip_and_receive_own_messages():
    spec = parse_bus_spec(f"virtual:test-{uuid.uuid4().hex[:8]}")
    frames = [can.Message(arbitration_id=0x100 + i, data=bytes([i] * (i % 9)), is_extended_id=False) for i in range(20)]
    with open_bus(spec, receive_own_messages=True) as a, open_bus(spec) as b:
        for msg in frames:
            a.send(msg)
        got = [b.recv(1.0) for _ in frames]
        echoed = [a.recv(1.0) for _ in frames]
        assert b.recv(0.05) is None
        b.send(frames[0])
        assert b.recv(0.05) is None, "receive_own_messages=False must not echo"
    for sent, recv, echo in zip(frames, got, echoed, strict=True):
        assert recv is not None and echo is not None
        assert (recv.arbitration_id, recv.data) == (sent.arbitration_id, sent.data) == (echo.arbitration_id, echo.data)


def _netns_json(*role: str, timeout: float = 60) -> dict:
    p = run_in_private_netns([sys.executable, __file__, *role], capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, f"exit {p.returncode}\nstdout: {p.stdout}\nstderr: {p.stderr}"
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.bus
def test_private_namespace_has_lo_alone_with_the_multicast_route():
    out = _netns_json("where")
    assert out["private"] is True and out["marker"] == "1"
    assert "224.0.0.0/4 dev lo" in out["route"] and "MULTICAST" in out["link"] and "UP" in out["link"]


@pytest.mark.bus
def test_a_sender_gets_its_own_frames_back():
    out = _netns_json("echo")
    print(f"\necho: sent {out['sent']}, got back {out['echoed']} with ids {out['ids']}")
    # udp_multicast echoes: the node layer must drop frames of ids it sends itself.
    assert out["echoed"] == out["sent"] == 3 and out["ids"] == [0x210, 0x211, 0x212]
    assert out["refused"] and "echoes every frame" in out["refused"]


@pytest.mark.bus
def test_two_processes_exchange_a_full_speed_burst_without_loss():
    out = _netns_json("pair", str(BURST))
    print(f"\nudp_multicast burst: sent {out['sent']} in {out['send_s'] * 1e3:.1f} ms, received {out['received']} "
          f"(in order: {out['in_order']}), sender's echo {out['echoed']}, receive buffer {out['rcvbuf']} bytes")  # fmt: skip
    assert out["rcvbuf"] >= RCVBUF_BYTES
    assert out["sent"] == BURST
    assert out["received"] == out["sent"], f"lost {out['sent'] - out['received']} frames"
    assert out["missing"] == [] and out["in_order"]
    assert out["echoed"] == out["sent"]


@pytest.mark.bus
def test_reexec_passes_the_exit_code_back(capfd):
    assert reexec_in_private_netns(["--help"]) == 0
    assert "sil" in capfd.readouterr().out
    assert reexec_in_private_netns(["sil", "--scenario", "no-such-runway", "--out", "/nonexistent/x"]) == 2


def test_no_unshare_or_no_permission_is_a_bus_error(monkeypatch):
    monkeypatch.delenv("HIL_NETNS", raising=False)
    import hil.bus.netns

    monkeypatch.setattr(hil.bus.netns, "_unshare", None)
    monkeypatch.setattr(hil.bus.netns.shutil, "which", lambda name: None)
    with pytest.raises(BusError, match="not installed"):
        run_in_private_netns(["true"])
    monkeypatch.setattr(hil.bus.netns.shutil, "which", lambda name: "/usr/bin/unshare")
    monkeypatch.setattr(hil.bus.netns.os, "geteuid", lambda: 1000)
    refused = subprocess.CompletedProcess([], 1, "", "unshare: unshare failed: Operation not permitted\n")
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: refused)
    with pytest.raises(BusError, match=r"\(not root\): unshare -n: .*Operation not permitted; unshare -r -n: .*Operation not "
                                       r"permitted\. To run on udp_multicast: .*sysctl -w kernel\.unprivileged_userns_clone=1.*"
                                       r"--bus socketcan:vcan0"):  # fmt: skip
        reexec_in_private_netns(["--help"])


def test_reexec_refuses_to_loop(monkeypatch):
    monkeypatch.setenv("HIL_NETNS", "1")
    with pytest.raises(BusError, match="HIL_NETNS"):
        reexec_in_private_netns(["--help"])


# ---- roles for the processes started inside the namespace (python tests/bus/test_bus.py ROLE) ----


def _frame(seq: int, arbitration_id: int = DATA_ID) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=seq.to_bytes(4, "little") + bytes(4), is_extended_id=False)


def _drain(bus: can.BusABC, count: int, first_timeout: float, idle_timeout: float) -> list[can.Message]:
    got = []
    msg = bus.recv(first_timeout)
    while msg is not None:
        got.append(msg)
        if len(got) == count:
            break
        msg = bus.recv(idle_timeout)
    return got


def _role(role: str, args: list[str]) -> dict:
    import os

    spec = parse_bus_spec("udp_multicast")
    if role == "where":
        ip = lambda *a: subprocess.run(["ip", *a], capture_output=True, text=True).stdout  # noqa: E731
        return {"private": in_private_netns(), "marker": os.environ.get("HIL_NETNS"),
                "route": ip("route", "show", "table", "all"), "link": ip("link", "show", "lo")}  # fmt: skip
    if role == "echo":
        with open_bus(spec) as bus:
            for i in range(3):
                bus.send(_frame(i, 0x210 + i))
            got = _drain(bus, 3, 2.0, 0.5)
        try:
            open_bus(spec, receive_own_messages=True).shutdown()
            refused = ""
        except BusError as exc:
            refused = str(exc)
        return {"sent": 3, "echoed": len(got), "ids": [m.arbitration_id for m in got], "refused": refused}
    n = int(args[0])
    if role == "rx":
        with open_bus(spec) as bus:
            print(json.dumps({"ready": hil.bus.transport.receive_buffer_bytes(bus)}), flush=True)
            seqs = [int.from_bytes(m.data[:4], "little") for m in _drain(bus, n, 20.0, 2.0)]
        return {"received": len(seqs), "in_order": seqs == sorted(seqs), "missing": sorted(set(range(n)) - set(seqs))[:20]}
    if role == "tx":
        with open_bus(spec) as bus:
            t0 = time.perf_counter()
            for i in range(n):
                bus.send(_frame(i))
            send_s = time.perf_counter() - t0
            echoed = len(_drain(bus, n, 2.0, 1.0))
        return {"sent": n, "send_s": send_s, "echoed": echoed}
    if role == "pair":
        rx = subprocess.Popen([sys.executable, __file__, "rx", str(n)], stdout=subprocess.PIPE, text=True)
        rcvbuf = json.loads(rx.stdout.readline())["ready"]  # the receiver has joined the group
        tx = subprocess.run([sys.executable, __file__, "tx", str(n)], capture_output=True, text=True, timeout=60)
        received = json.loads(rx.communicate(timeout=60)[0].strip().splitlines()[-1])
        return {"rcvbuf": rcvbuf, **json.loads(tx.stdout.strip().splitlines()[-1]), **received}
    raise SystemExit(f"unknown role {role!r}")


if __name__ == "__main__":
    print(json.dumps(_role(sys.argv[1], sys.argv[2:])), flush=True)
