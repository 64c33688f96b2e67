"""The rig's CAN bus, opened from a spec string.

Spec forms (``parse_bus_spec``)::

    socketcan:CHANNEL       kernel SocketCAN, e.g. socketcan:vcan0, socketcan:can0
    udp_multicast[:GROUP]   python-can's UDP multicast bus, IPv4 group (default 239.74.163.2)
    virtual:NAME            python-can's in-process virtual bus (tests)
    auto                    socketcan:vcan0 if vcan0 exists here and is up, else udp_multicast

All buses carry classical CAN (``fd=False``), as the DBC does.

udp_multicast, unlike a CAN controller:

- It binds on every interface of its network namespace, so ``open_bus`` opens it only inside a
  private namespace whose only interface is ``lo`` (see ``hil.bus.netns``); elsewhere it raises
  BusError before any socket exists.
- It hands a sender its own frames back, and python-can refuses ``receive_own_messages=True``.
  A node must therefore drop received frames whose ids it sends itself (the node layer does).
- It has no arbitration and no bitrate: bus load and timing measured on it do not carry over.
- Bursts overflow the default socket receive buffer (thousands of frames lost at full speed),
  so ``open_bus`` raises it to 4 MiB; it does the same for socketcan.
"""

from __future__ import annotations

import ipaddress
import logging
import re
import socket
from dataclasses import dataclass
from pathlib import Path

import can
from can.interfaces.udp_multicast import UdpMulticastBus

from hil.errors import BusError, ConfigError
from hil.bus.netns import in_private_netns, interfaces

log = logging.getLogger(__name__)

FORMS = "socketcan:CHANNEL, udp_multicast, udp_multicast:GROUP (IPv4 multicast), virtual:NAME or auto"
DEFAULT_GROUP = UdpMulticastBus.DEFAULT_GROUP_IPv4
UDP_PORT = 43113  # python-can's default, passed explicitly so every node agrees across versions
RCVBUF_BYTES = 4 * 1024 * 1024  # held every frame of a 5,000-frame burst at full speed
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)  # Linux value; Python does not export it
IFF_UP = 0x1
SYS_CLASS_NET = Path("/sys/class/net")

_IFNAME = re.compile(r"[A-Za-z0-9_.-]{1,15}")  # Linux IFNAMSIZ - 1, no '/', ':' or spaces
_NAME = re.compile(r"[A-Za-z0-9_.-]+")


@dataclass(frozen=True)
class BusSpec:
    """A parsed bus spec. ``interface`` is python-can's interface name; ``str()`` gives back a
    spec that ``parse_bus_spec`` reads (to hand on to child processes)."""

    interface: str  # "socketcan", "udp_multicast" or "virtual"
    channel: str  # interface name, IPv4 multicast group, or virtual bus name

    def __str__(self) -> str:
        return f"{self.interface}:{self.channel}"


def _vcan0_up() -> bool:
    # sysfs shows the namespace it was mounted in; ask this namespace whether vcan0 exists at all.
    if "vcan0" not in interfaces():
        return False
    try:
        return bool(int((SYS_CLASS_NET / "vcan0" / "flags").read_text(), 16) & IFF_UP)
    except (OSError, ValueError):
        return False


def parse_bus_spec(text: str, source: str = "--bus", key: str = "bus") -> BusSpec:
    """Parse a spec string; raise ConfigError naming ``source``, ``key`` and the spec."""
    kind, sep, arg = text.strip().partition(":") if isinstance(text, str) else ("", "", "")
    if kind == "auto" and not sep:
        return BusSpec("socketcan", "vcan0") if _vcan0_up() else BusSpec("udp_multicast", DEFAULT_GROUP)
    if kind == "udp_multicast":
        group = arg if sep else DEFAULT_GROUP
        try:
            address = ipaddress.ip_address(group)
        except ValueError:
            address = None
        if not (isinstance(address, ipaddress.IPv4Address) and address.is_multicast):
            raise ConfigError(source, key, "udp_multicast:GROUP with an IPv4 multicast group (224.0.0.0/4)", text)
        return BusSpec("udp_multicast", group)
    if kind == "socketcan" and _IFNAME.fullmatch(arg):
        return BusSpec("socketcan", arg)
    if kind == "virtual" and _NAME.fullmatch(arg):
        return BusSpec("virtual", arg)
    raise ConfigError(source, key, f"a bus spec: {FORMS}", text)


def describe(spec: BusSpec) -> str:
    """One line for logs: the spec and what kind of bus it is."""
    what = {
        "socketcan": "kernel SocketCAN, classical CAN",
        "udp_multicast": f"UDP multicast port {UDP_PORT} on lo of a private network namespace; "
        "echoes own frames, no arbitration or bitrate",
        "virtual": "python-can in-process virtual bus",
    }.get(spec.interface, "unknown interface")
    return f"{spec} ({what})"


def open_bus(spec: BusSpec, *, receive_own_messages: bool = False) -> can.BusABC:
    """Open the bus ``spec`` names.

    Raises BusError: udp_multicast outside a private network namespace or with
    ``receive_own_messages=True`` (both before any socket is made); an opening failure (the
    message names the spec); or a python-can whose socket this module cannot find.
    """
    if spec.interface == "udp_multicast":
        if receive_own_messages:
            raise BusError(f"{spec}: receive_own_messages=True is not supported (the bus echoes every frame "
                           "back to its sender anyway; drop frames of the ids you send)")  # fmt: skip
        if not in_private_netns():
            raise BusError(f"{spec}: refused here (interfaces {', '.join(interfaces())}): udp_multicast binds "
                           "on every interface, so it runs only in a private network namespace with only lo "
                           "(unshare -n, see hil.bus.netns)")  # fmt: skip
        kwargs = {"channel": spec.channel, "port": UDP_PORT, "fd": False}
    elif spec.interface == "socketcan":
        kwargs = {"channel": spec.channel, "fd": False, "receive_own_messages": receive_own_messages}
    elif spec.interface == "virtual":
        kwargs = {"channel": spec.channel, "receive_own_messages": receive_own_messages}
    else:
        raise BusError(f"{spec}: unknown interface {spec.interface!r}; expected {FORMS}")
    try:
        bus = can.Bus(interface=spec.interface, **kwargs)
    except (OSError, can.CanError) as exc:
        raise BusError(f"{spec}: could not open the bus: {exc}") from exc
    if spec.interface != "virtual":
        try:
            _raise_receive_buffer(bus, spec)
        except BaseException:
            bus.shutdown()
            raise
    return bus


def _socket_of(bus: can.BusABC) -> socket.socket | None:
    if isinstance(bus, UdpMulticastBus):
        sock = getattr(getattr(bus, "_multicast", None), "_socket", None)
    else:
        sock = getattr(bus, "socket", None)
    return sock if isinstance(sock, socket.socket) else None


def receive_buffer_bytes(bus: can.BusABC) -> int | None:
    """The kernel's receive buffer of the bus's socket (Linux reports twice what was set), or
    None for a bus without one (virtual)."""
    sock = _socket_of(bus)
    return None if sock is None else sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)


def _raise_receive_buffer(bus: can.BusABC, spec: BusSpec) -> None:
    sock = _socket_of(bus)
    if sock is None:
        where = "bus._multicast._socket" if spec.interface == "udp_multicast" else "bus.socket"
        raise BusError(f"{spec}: cannot raise the receive buffer: expected a socket at {where} "
                       f"(python-can {can.__version__} moved it; update hil/bus/transport.py)")  # fmt: skip
    try:
        try:
            # FORCE (root) ignores net.core.rmem_max, which a network namespace cannot raise.
            sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, RCVBUF_BYTES)
        except PermissionError:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        got = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    except OSError as exc:
        raise BusError(f"{spec}: cannot raise the receive buffer: {exc}") from exc
    if got < RCVBUF_BYTES:
        log.warning("%s: receive buffer is %d bytes, asked for %d (net.core.rmem_max); bursts may be lost",
                    spec, got, RCVBUF_BYTES)  # fmt: skip
