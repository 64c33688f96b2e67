"""SocketCAN socket options the nodes set on their own socket.

Kernel receive filter: a node drops, in the kernel, the DBC's messages it neither reads nor
sends, so another node's traffic never wakes it. Frames of ids the DBC does not know still
come through: a stray sender on the bus is worth counting (``unknown_ids``), not hiding. That
is "every id except these", which SocketCAN expresses as one inverted filter per dropped id,
joined with AND (``CAN_RAW_JOIN_FILTERS``, Linux 4.1 and later); python-can's filter dicts have
neither, so the option is set on the socket here.

Error frames: python-can's SocketCAN bus already asks for every error class
(``CAN_RAW_ERR_FILTER``); the node counts them (``error_frames``).
"""

from __future__ import annotations

import socket
import struct

import can

CAN_INV_FILTER = 0x20000000  # linux/can.h: the filter matches when the id does NOT match
_STD_EXACT = socket.CAN_EFF_FLAG | socket.CAN_RTR_FLAG | 0x7FF  # a standard data frame, exactly this id


def drop_in_kernel(bus: can.BusABC, frame_ids: list[int]) -> bool:
    """Drop standard data frames with these ids in the kernel, pass everything else. True if
    set; False for a bus without a SocketCAN socket (the node then sorts by id itself, as it
    always does) or with nothing to drop."""
    sock = getattr(bus, "socket", None)
    if not frame_ids or not isinstance(sock, socket.socket) or sock.family != getattr(socket, "AF_CAN", -1):
        return False
    packed = b"".join(struct.pack("=II", fid | CAN_INV_FILTER, _STD_EXACT) for fid in sorted(frame_ids))
    sock.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_JOIN_FILTERS, 1)
    sock.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, packed)
    return True
