"""The rig's CAN bus, opened from a spec string.

Spec forms (``parse_bus_spec``)::

    socketcan:CHANNEL       kernel SocketCAN, e.g. socketcan:vcan0, socketcan:can0
    udp_multicast[:GROUP]   python-can's UDP multicast bus, IPv4 group (default 239.74.163.2)
    virtual:NAME            python-can's in-process virtual bus (tests)
    auto                    python-can's configuration if it names an interface (hil.bus.adapters),
                            else socketcan:vcan0 if vcan0 exists here and is up, else udp_multicast
    INTERFACE:CHANNEL,k=v   any adapter python-can knows (pcan, kvaser, slcan, vector, ...) with its
                            keyword arguments; context:NAME a section of python-can's can.conf
                            (hil.bus.adapters; every command also takes python-can's -i/-c/-b options)

The rig's buses carry classical CAN (``fd=False``) unless the spec says ``fd=true``.

udp_multicast, unlike a CAN controller:

- It binds on every interface of its network namespace, so ``open_bus`` opens it only inside a
  private namespace whose only interface is ``lo`` (see ``hil.bus.netns``); elsewhere it raises
  BusError before any socket exists.
- It hands a sender its own frames back, and python-can refuses ``receive_own_messages=True``.
  A node must therefore drop received frames whose ids it sends itself (the node layer does).
- It has no arbitration and no bitrate: bus load and timing measured on it do not carry over.
- Bursts overflow the default socket receive buffer (thousands of frames lost at full speed),
  so ``open_bus`` raises it to 4 MiB; it does the same for socketcan.

Receive filters (``open_bus(..., can_filters=...)``, python-can's filter dicts; ``id_filters``
builds them for exact standard ids): on socketcan they go into the kernel (CAN_RAW_FILTER), so a
frame of another id never wakes the process, and ``open_bus`` fails rather than let python-can
fall back to filtering in Python unnoticed; ``kernel_filters`` reads them back from the
socket. udp_multicast and virtual have no such filter: python-can drops the other ids in
``recv``, after they were read. Error frames (socketcan) pass any id filter: they are selected by
the error mask, which python-can opens to every class.
"""

from __future__ import annotations

import ipaddress
import logging
import re
import socket
import struct
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import can
from can.interfaces.udp_multicast import UdpMulticastBus

from hil.bus.netns import in_private_netns, interfaces
from hil.errors import BusError, ConfigError

log = logging.getLogger(__name__)

FORMS = ("socketcan:CHANNEL, udp_multicast, udp_multicast:GROUP (IPv4 multicast), virtual:NAME, auto, "
         "INTERFACE:CHANNEL[,key=value...] for any python-can interface, or context:NAME")  # fmt: skip
DEFAULT_GROUP = UdpMulticastBus.DEFAULT_GROUP_IPv4
UDP_PORT = 43113  # python-can's default, passed explicitly so every node agrees across versions
RCVBUF_BYTES = 4 * 1024 * 1024  # held every frame of a 5,000-frame burst at full speed
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)  # Linux value; Python does not export it
IFF_UP = 0x1
CAN_SFF_MASK = 0x7FF
CAN_EFF_FLAG = 0x80000000
CAN_EFF_MASK = 0x1FFFFFFF
# linux/can.h and linux/can/raw.h: the kernel's filter is pairs of u32 (can_id, can_mask)
SOL_CAN_RAW = getattr(socket, "SOL_CAN_RAW", 101)
CAN_RAW_FILTER = getattr(socket, "CAN_RAW_FILTER", 1)
# the kernel takes up to 512 filters, but Python's getsockopt reads at most 1024 bytes, and
# open_bus reads every filter back: 128 pairs of u32
CAN_RAW_FILTER_MAX = 128
SYS_CLASS_NET = Path("/sys/class/net")

_IFNAME = re.compile(r"[A-Za-z0-9_.-]{1,15}")  # Linux IFNAMSIZ - 1, no '/', ':' or spaces
_NAME = re.compile(r"[A-Za-z0-9_.-]+")


@dataclass(frozen=True)
class BusSpec:
    """A parsed bus spec. ``interface`` is python-can's interface name; ``str()`` gives back a
    spec that ``parse_bus_spec`` reads (to hand on to child processes)."""

    interface: str  # "socketcan", "udp_multicast", "virtual", or any python-can interface
    channel: str  # interface name, IPv4 multicast group, virtual bus name, or the adapter's channel
    options: tuple[tuple[str, object], ...] = ()  # can.Bus keyword arguments (bitrate, fd, ...), sorted

    def __str__(self) -> str:
        extra = "".join(f",{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in self.options)
        return f"{self.interface}:{self.channel}{extra}"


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
    from hil.bus import adapters

    kind, sep, rest = text.strip().partition(":") if isinstance(text, str) else ("", "", "")
    arg, comma, opts = rest.partition(",")
    options = adapters.parse_options(opts, source, key, text) if comma else ()
    if kind == "auto" and not sep:
        configured = adapters.from_config(None, source, key, text)
        if configured is not None:
            return BusSpec(*configured)
        return BusSpec("socketcan", "vcan0") if _vcan0_up() else BusSpec("udp_multicast", DEFAULT_GROUP)
    if kind == "context" and _NAME.fullmatch(arg) and not comma:
        return BusSpec(*adapters.from_config(arg, source, key, text))
    if kind == "udp_multicast":
        group = arg if sep else DEFAULT_GROUP
        try:
            address = ipaddress.ip_address(group)
        except ValueError:
            address = None
        if not (isinstance(address, ipaddress.IPv4Address) and address.is_multicast):
            raise ConfigError(source, key, "udp_multicast:GROUP with an IPv4 multicast group (224.0.0.0/4)", text)
        return BusSpec("udp_multicast", group, options)
    if kind == "socketcan" and _IFNAME.fullmatch(arg):
        return BusSpec("socketcan", arg, options)
    if kind == "virtual" and _NAME.fullmatch(arg):
        return BusSpec("virtual", arg, options)
    if kind in can.VALID_INTERFACES and kind not in ("socketcan", "udp_multicast", "virtual") and arg:
        return BusSpec(kind, arg, options)
    raise ConfigError(source, key, f"a bus spec: {FORMS}", text)


def describe(spec: BusSpec) -> str:
    """One line for logs: the spec and what kind of bus it is."""
    what = {
        "socketcan": "kernel SocketCAN, classical CAN",
        "udp_multicast": f"UDP multicast port {UDP_PORT} on lo of a private network namespace; "
        "echoes own frames, no arbitration or bitrate",
        "virtual": "python-can in-process virtual bus",
    }.get(spec.interface, f"python-can's {spec.interface} interface")
    return f"{spec} ({what})"


def id_filters(frame_ids: Iterable[int]) -> list[dict]:
    """python-can filters passing exactly these frames and nothing else: 11-bit ids, and 29-bit
    ids as frame keys (``hil.bus.codec.frame_key``: ``EFF_FLAG`` set)."""
    out = []
    for fid in sorted(set(frame_ids)):
        extended = isinstance(fid, int) and bool(fid & CAN_EFF_FLAG)
        ident = fid & ~CAN_EFF_FLAG if extended else fid
        if not (isinstance(fid, int) and 0 <= ident <= (CAN_EFF_MASK if extended else CAN_SFF_MASK)):
            raise ValueError(f"id_filters: {fid!r} is neither an 11-bit CAN id nor a 29-bit one marked with CAN_EFF_FLAG")
        out.append({"can_id": ident, "can_mask": CAN_EFF_MASK if extended else CAN_SFF_MASK, "extended": extended})
    return out


def _checked_filters(spec: BusSpec, can_filters: Sequence[Mapping] | None) -> list[dict] | None:
    if can_filters is None:
        return None
    filters = [dict(f) for f in can_filters]
    if not filters:
        # python-can reads an empty list as "no filter": it would pass every frame
        raise BusError(f"{spec}: can_filters is empty, which python-can takes as 'receive everything'; "
                       "pass None for that, or at least one filter")  # fmt: skip
    if len(filters) > CAN_RAW_FILTER_MAX:
        raise BusError(f"{spec}: {len(filters)} filters, open_bus takes at most {CAN_RAW_FILTER_MAX}")
    for f in filters:
        if not (isinstance(f.get("can_id"), int) and isinstance(f.get("can_mask"), int)) or set(f) - {"can_id", "can_mask", "extended"}:
            raise BusError(f"{spec}: a filter needs int can_id and can_mask (and optionally extended), got {f!r}")
    return filters


def open_bus(spec: BusSpec, *, receive_own_messages: bool = False,
             can_filters: Sequence[Mapping] | None = None) -> can.BusABC:  # fmt: skip
    """Open the bus ``spec`` names.

    ``can_filters``: python-can filter dicts (``id_filters`` makes them); the bus then delivers
    only frames matching one of them, and error frames. None: every frame.

    Raises BusError: udp_multicast outside a private network namespace or with
    ``receive_own_messages=True`` (both before any socket is made); an empty or malformed
    ``can_filters`` (before any socket is made); an opening failure (the message names the
    spec); socketcan filters the kernel did not take; or a python-can whose socket this module
    cannot find.
    """
    filters = _checked_filters(spec, can_filters)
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
        from hil.bus.adapters import open_adapter

        return open_adapter(spec.interface, spec.channel, {"receive_own_messages": receive_own_messages, **dict(spec.options)},
                            filters)  # fmt: skip
    kwargs.update(spec.options)
    try:
        bus = can.Bus(interface=spec.interface, can_filters=filters, **kwargs)
    except (OSError, can.CanError, TypeError) as exc:
        raise BusError(f"{spec}: could not open the bus: {exc}") from exc
    try:
        if spec.interface != "virtual":
            _raise_receive_buffer(bus, spec)
        if filters is not None and spec.interface == "socketcan":
            _check_kernel_filters(bus, spec, filters)
    except BaseException:
        bus.shutdown()
        raise
    return bus


def kernel_filters(bus: can.BusABC) -> list[tuple[int, int]] | None:
    """The (can_id, can_mask) pairs in the kernel's CAN_RAW_FILTER of a socketcan bus, flags
    included (CAN_EFF_FLAG marks "extended ids only" or, in the mask, "standard or extended
    decided"); None for a bus without a CAN_RAW socket."""
    sock = _socket_of(bus)
    if sock is None or sock.family != getattr(socket, "AF_CAN", -1):
        return None
    raw = sock.getsockopt(SOL_CAN_RAW, CAN_RAW_FILTER, 8 * CAN_RAW_FILTER_MAX)
    words = struct.unpack(f"={len(raw) // 4}I", raw)
    return list(zip(words[0::2], words[1::2], strict=False))


def _check_kernel_filters(bus: can.BusABC, spec: BusSpec, filters: list[dict]) -> None:
    # python-can logs and filters in Python when the setsockopt fails; a node that believes the
    # kernel filters would then silently pay for every frame on the bus
    want = []
    for f in filters:
        can_id, mask = f["can_id"], f["can_mask"]
        if "extended" in f:
            mask |= CAN_EFF_FLAG
            can_id |= CAN_EFF_FLAG if f["extended"] else 0
        want.append((can_id, mask))
    try:
        got = kernel_filters(bus)
    except OSError as exc:
        raise BusError(f"{spec}: cannot read back the kernel's receive filters: {exc}") from exc
    if got is None or sorted(got) != sorted(want):
        raise BusError(f"{spec}: the kernel's receive filters are {got}, expected {want} (python-can "
                       f"{can.__version__} filtering in Python instead?)")  # fmt: skip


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
