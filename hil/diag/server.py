"""The brake ECU's UDS server (ISO 14229-1): a request's bytes in, its responses' bytes out.

Services: DiagnosticSessionControl 0x10 (default 0x01, extended 0x03), ECUReset 0x11 (hard
reset 0x01, extended session only, never while rolling), ClearDiagnosticInformation 0x14 (all,
0xFFFFFF, or one DTC; it writes the memory, so it answers responsePending 0x78 first when that
takes longer than P2), ReadDTCInformation 0x19 (0x01 number by status mask, 0x02 by status mask,
0x04 snapshot record by DTC number, 0x0A supported DTCs), ReadDataByIdentifier 0x22 (one or more
DIDs), TesterPresent 0x3E. The suppress-positive-response bit (0x80 of the sub-function) is
honoured where the standard has a sub-function. Negative responses, 0x7F SID NRC, with the
standard's codes: 0x11 service not supported, 0x12 sub-function not supported, 0x13 incorrect
length, 0x22 conditions not correct, 0x31 request out of range, 0x7F service not supported in
the active session, 0x78 response pending. A non-default session falls back to the default S3
after the tester's last request. A functional request the ECU cannot serve gets no answer, as
the standard has it.

Pure: time is an argument; ``handle`` returns (when to send, bytes) pairs and the ECU's node
sends them on its ISO-TP link (``hil.diag.link``).
"""

from __future__ import annotations

import struct
from collections.abc import Callable

from hil.diag.description import Description
from hil.diag.dtc import AVAILABILITY_MASK, DtcMemory, Snapshot

DEFAULT, EXTENDED = 0x01, 0x03
NRC = {
    0x11: "serviceNotSupported", 0x12: "subFunctionNotSupported", 0x13: "incorrectMessageLengthOrInvalidFormat",
    0x22: "conditionsNotCorrect", 0x31: "requestOutOfRange", 0x78: "requestCorrectlyReceivedResponsePending",
    0x7F: "serviceNotSupportedInActiveSession",
}  # fmt: skip
SNAPSHOT_RECORD = 0x01
# the snapshot record's data identifiers: ground speed (0.01 m/s), commanded and applied torques
# (left, right; 2 N m a bit: 0-131 kN m), the run's time (ms)
SNAPSHOT_DIDS = (0x0200, 0x0201, 0x0202, 0x0203)
_ROLLING_MPS = 1.0  # ECUReset refused (conditionsNotCorrect) above this ground speed


class UdsServer:
    """``read_did(name)`` gives a DID's bytes (the node's live values); ``speed_mps()`` the
    ground speed now, for ECUReset's condition; ``on_reset()`` what a reset does to the ECU."""

    def __init__(self, desc: Description, memory: DtcMemory, read_did: Callable[[str], bytes],
                 speed_mps: Callable[[], float], on_reset: Callable[[], None] = lambda: None):  # fmt: skip
        self.desc, self.memory = desc, memory
        self.read_did, self.speed_mps, self.on_reset = read_did, speed_mps, on_reset
        self.session = DEFAULT
        self.last_request_s = 0.0
        self.requests = 0
        self.negative: dict[int, int] = {}  # NRC -> times answered
        self._dids = {d.id: d.name for d in desc.dids}
        self._services = {0x10: self._session, 0x11: self._reset, 0x14: self._clear, 0x19: self._dtc_info,
                          0x22: self._read, 0x3E: self._present}  # fmt: skip

    def tick(self, now_s: float) -> None:
        if self.session != DEFAULT and now_s - self.last_request_s > self.desc.s3_s:
            self.session = DEFAULT

    def handle(self, req: bytes, now_s: float, *, functional: bool = False) -> list[tuple[float, bytes]]:
        self.tick(now_s)
        self.last_request_s = now_s
        self.requests += 1
        if not req:
            return []
        sid = req[0]
        handler = self._services.get(sid)
        out = handler(req, now_s) if handler else [(now_s, self._nrc(sid, 0x11))]
        if functional:  # a functional request is answered only where it succeeded
            out = [(t, r) for t, r in out if r[0] != 0x7F]
        return out

    # ---- the services
    def _session(self, req: bytes, now_s: float):
        if len(req) != 2:
            return [(now_s, self._nrc(0x10, 0x13))]
        sub, quiet = req[1] & 0x7F, req[1] & 0x80
        if sub not in (DEFAULT, EXTENDED):
            return [(now_s, self._nrc(0x10, 0x12))]
        self.session = sub
        p2, p2_star = round(self.desc.p2_s * 1e3), round(self.desc.p2_star_s * 1e2)  # ms; 10 ms units
        return [] if quiet else [(now_s, bytes([0x50, sub]) + struct.pack(">HH", p2, p2_star))]

    def _reset(self, req: bytes, now_s: float):
        if len(req) != 2:
            return [(now_s, self._nrc(0x11, 0x13))]
        sub, quiet = req[1] & 0x7F, req[1] & 0x80
        if sub != 0x01:
            return [(now_s, self._nrc(0x11, 0x12))]
        if self.session != EXTENDED:
            return [(now_s, self._nrc(0x11, 0x7F))]
        if self.speed_mps() > _ROLLING_MPS:
            return [(now_s, self._nrc(0x11, 0x22))]
        self.on_reset()
        self.session = DEFAULT
        return [] if quiet else [(now_s, bytes([0x51, sub]))]

    def _clear(self, req: bytes, now_s: float):
        if len(req) != 4:
            return [(now_s, self._nrc(0x14, 0x13))]
        if not self.memory.clear(int.from_bytes(req[1:4], "big")):
            return [(now_s, self._nrc(0x14, 0x31))]
        done = now_s + self.desc.clear_time_s
        if self.desc.clear_time_s < self.desc.p2_s:
            return [(done, b"\x54")]
        return [(now_s, self._nrc(0x14, 0x78)), (done, b"\x54")]

    def _dtc_info(self, req: bytes, now_s: float):
        if len(req) < 2:
            return [(now_s, self._nrc(0x19, 0x13))]
        sub = req[1] & 0x7F
        if sub in (0x01, 0x02):
            if len(req) != 3:
                return [(now_s, self._nrc(0x19, 0x13))]
            found = self.memory.matching(req[2])
            if sub == 0x01:
                return [(now_s, bytes([0x59, 0x01, AVAILABILITY_MASK, 0x01]) + struct.pack(">H", len(found)))]
            return [(now_s, bytes([0x59, 0x02, AVAILABILITY_MASK]) + b"".join(_dtc_bytes(n, st) for n, st in found))]
        if sub == 0x0A:
            if len(req) != 2:
                return [(now_s, self._nrc(0x19, 0x13))]
            return [(now_s, bytes([0x59, 0x0A, AVAILABILITY_MASK]) + b"".join(_dtc_bytes(n, st) for n, st in self.memory.supported()))]
        if sub == 0x04:
            return [(now_s, self._snapshot(req))]
        return [(now_s, self._nrc(0x19, 0x12))]

    def _snapshot(self, req: bytes) -> bytes:
        if len(req) != 6:
            return self._nrc(0x19, 0x13)
        number, record = int.from_bytes(req[2:5], "big"), req[5]
        if number not in self.memory.entries or record not in (SNAPSHOT_RECORD, 0xFF):
            return self._nrc(0x19, 0x31)
        status = self.memory.entries[number].status & AVAILABILITY_MASK
        out = bytes([0x59, 0x04]) + _dtc_bytes(number, status)
        snap = self.memory.snapshot(number)
        return out if snap is None else out + bytes([SNAPSHOT_RECORD, len(SNAPSHOT_DIDS)]) + snapshot_bytes(snap)

    def _read(self, req: bytes, now_s: float):
        if len(req) < 3 or len(req) % 2 != 1:
            return [(now_s, self._nrc(0x22, 0x13))]
        ids = [int.from_bytes(req[i:i + 2], "big") for i in range(1, len(req), 2)]
        if any(i not in self._dids for i in ids):
            return [(now_s, self._nrc(0x22, 0x31))]
        return [(now_s, b"\x62" + b"".join(struct.pack(">H", i) + self.read_did(self._dids[i]) for i in ids))]

    def _present(self, req: bytes, now_s: float):
        if len(req) != 2:
            return [(now_s, self._nrc(0x3E, 0x13))]
        if req[1] & 0x7F != 0x00:
            return [(now_s, self._nrc(0x3E, 0x12))]
        return [] if req[1] & 0x80 else [(now_s, b"\x7e\x00")]

    def _nrc(self, sid: int, code: int) -> bytes:
        self.negative[code] = self.negative.get(code, 0) + 1
        return bytes([0x7F, sid, code])


def _dtc_bytes(number: int, status: int) -> bytes:
    return number.to_bytes(3, "big") + bytes([status])


def snapshot_bytes(s: Snapshot) -> bytes:
    """Record 1's identifiers and values, as ReadDTCInformation 0x04 carries them."""
    def u16(x: float, scale: float) -> int:
        return min(max(round(x / scale), 0), 0xFFFF)

    return (struct.pack(">HH", SNAPSHOT_DIDS[0], u16(s.speed_mps, 0.01))
            + struct.pack(">HHH", SNAPSHOT_DIDS[1], u16(s.cmd_left_Nm, 2.0), u16(s.cmd_right_Nm, 2.0))
            + struct.pack(">HHH", SNAPSHOT_DIDS[2], u16(s.applied_left_Nm, 2.0), u16(s.applied_right_Nm, 2.0))
            + struct.pack(">HI", SNAPSHOT_DIDS[3], min(max(round(s.t_s * 1e3), 0), 0xFFFFFFFF)))  # fmt: skip


def parse_snapshot(data: bytes) -> dict:
    """The inverse of ``snapshot_bytes`` (what follows record number and count), by name."""
    speed, = struct.unpack(">H", data[2:4])
    cl, cr = struct.unpack(">HH", data[6:10])
    al, ar = struct.unpack(">HH", data[12:16])
    ms, = struct.unpack(">I", data[18:22])
    return {"t_s": ms / 1e3, "speed_mps": speed * 0.01, "cmd_left_Nm": cl * 2.0, "cmd_right_Nm": cr * 2.0,
            "applied_left_Nm": al * 2.0, "applied_right_Nm": ar * 2.0}  # fmt: skip
