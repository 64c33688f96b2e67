"""The ECU's end of the diagnostic link: ISO-TP (can-isotp's protocol logic) on the node's own
bus, served from the node's loop, with no thread of its own.

The node hands over every frame on the request and functional ids (``feed``) and calls
``service`` each time round its loop: that turns can-isotp's state machine (flow control,
consecutive frames, its timers), passes each whole request to the UDS server and sends the
responses when they are due (a response pending first, the answer later). Nothing here blocks,
so a tester polling as fast as it can costs the node's cycle only the microseconds its frames
take. A functional request is a single frame by the standard; it is taken apart here.
"""

from __future__ import annotations

from collections import deque

import can

from hil.diag.description import Description
from hil.diag.server import UdsServer


class IsoTpLink:
    def __init__(self, bus: can.BusABC, desc: Description, server: UdsServer):
        import isotp

        self.bus, self.desc, self.server = bus, desc, server
        self._rx: deque = deque()
        self._pending: list[tuple[float, bytes]] = []
        self.sent_frames = 0
        self.send_errors = 0
        self.ignored = 0  # frames on the diagnostic ids that were not requests (our own echoes)
        addr = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=desc.response_id, rxid=desc.request_id)
        params = {"stmin": desc.stmin_ms, "blocksize": desc.blocksize, "tx_padding": desc.padding, "tx_data_length": 8,
                  "tx_data_min_length": 8, "rx_flowcontrol_timeout": 1000, "rx_consecutive_frame_timeout": 1000}  # fmt: skip
        self._isotp = isotp
        self.tp = isotp.TransportLayerLogic(rxfn=self._next_frame, txfn=self._send, address=addr, params=params)

    @property
    def ids(self) -> tuple[int, ...]:
        """The ids whose frames the node hands over (the response id too: its echo on udp_multicast)."""
        return self.desc.request_id, self.desc.functional_id, self.desc.response_id

    def feed(self, msg: can.Message, now_s: float) -> None:
        if msg.arbitration_id == self.desc.request_id and not msg.is_extended_id:
            self._rx.append(self._isotp.CanMessage(arbitration_id=msg.arbitration_id, dlc=msg.dlc, data=bytes(msg.data)))
        elif msg.arbitration_id == self.desc.functional_id and not msg.is_extended_id and msg.data:
            n = msg.data[0] & 0x0F
            if msg.data[0] >> 4 == 0 and 0 < n < len(msg.data):  # a single frame: PCI 0x0N, then N bytes
                self._pending += self.server.handle(bytes(msg.data[1:1 + n]), now_s, functional=True)
        else:
            self.ignored += 1

    def service(self, now_s: float) -> None:
        """Turn the link: frames in, whole requests to the server, due responses out."""
        self.server.tick(now_s)
        self.tp.process()
        while (req := self.tp.recv()) is not None:
            self._pending += self.server.handle(bytes(req), now_s)
        if self._pending and not self.tp.transmitting():
            due = [p for p in self._pending if p[0] <= now_s]
            if due:
                first = min(due, key=lambda p: p[0])  # one transfer at a time, in the order they fall due
                self._pending.remove(first)
                self.tp.send(first[1])
                self.tp.process()

    @property
    def busy(self) -> bool:
        """A transfer under way or a response still to send: the node's loop should come back soon."""
        return bool(self._pending) or self.tp.transmitting() or bool(self._rx)

    def _next_frame(self):
        return self._rx.popleft() if self._rx else None

    def _send(self, m) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=m.arbitration_id, data=m.data, is_extended_id=False))
            self.sent_frames += 1
        except (can.CanError, OSError):
            self.send_errors += 1  # a full queue or a gone bus: the tester times out and says so
