"""SocketCAN socket options the nodes set on their own socket.

Kernel receive filter: a node drops, in the kernel, the DBC's messages it neither reads nor
sends, so another node's traffic never wakes it. Frames of ids the DBC does not know still
come through: a stray sender on the bus is worth counting (``unknown_ids``), not hiding. That
is "every id except these". SocketCAN ORs its filters, so the filter is a cover of the
complement: one (id, mask) prefix block per run of standard ids holding none of the dropped
ones (at most 11 per dropped id), plus every extended frame and every remote frame.

Not inverted filters joined with ``CAN_RAW_JOIN_FILTERS``, which say the same more briefly:
with joined filters the kernel delivers a frame only once it matched every filter, and an
error frame matches only the error mask, never an id filter, so a node with two or more
joined filters never sees one (measured on Linux 6.1: 0 of 1 error frames counted).

Error frames: python-can's SocketCAN bus already asks for every error class
(``CAN_RAW_ERR_FILTER``), which id filters do not affect; the node counts them (``error_frames``).
"""

from __future__ import annotations

import socket
import struct

import can

SFF_BITS = 11
CAN_RAW_FILTER_MAX = 512  # linux/can/raw.h: more filters than this, and the node sorts by id itself
_FLAGS = socket.CAN_EFF_FLAG | socket.CAN_RTR_FLAG  # in a mask: the frame's kind must match too


def complement_filters(frame_ids: list[int]) -> list[tuple[int, int]]:
    """(can_id, can_mask) pairs that together pass every frame except standard data frames
    with these ids: extended frames, remote frames, and prefix blocks of the standard ids
    covering all the others."""
    drop = sorted(set(frame_ids))
    out = [(socket.CAN_EFF_FLAG, socket.CAN_EFF_FLAG), (socket.CAN_RTR_FLAG, _FLAGS)]

    def cover(prefix: int, length: int) -> None:
        shift = SFF_BITS - length
        inside = [d for d in drop if d >> shift == prefix]
        if not inside:
            out.append((prefix << shift, _FLAGS | (((1 << length) - 1) << shift)))
        elif length < SFF_BITS:
            cover(prefix << 1, length + 1)
            cover(prefix << 1 | 1, length + 1)

    cover(0, 0)
    return out


def drop_in_kernel(bus: can.BusABC, frame_ids: list[int]) -> bool:
    """Drop standard data frames with these ids in the kernel, pass everything else (error
    frames included). True if set; False for a bus without a SocketCAN socket (the node then
    sorts by id itself, as it always does) or with nothing to drop."""
    sock = getattr(bus, "socket", None)
    if not frame_ids or not isinstance(sock, socket.socket) or sock.family != getattr(socket, "AF_CAN", -1):
        return False
    filters = complement_filters(frame_ids)
    if len(filters) > CAN_RAW_FILTER_MAX:
        return False
    packed = b"".join(struct.pack("=II", can_id, mask) for can_id, mask in filters)
    sock.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, packed)
    return True
