"""A babbling node: one id sent as fast as the bus takes it, a process of its own.

    python -m hil.inject.babble --bus SPEC --duration 2 [--id 0x000] [--data HEX]

It prints READY when its bus is open, then one BABBLE line with what it sent.
"""

from __future__ import annotations

import argparse
import sys
import time

import can


def babble(bus: can.BusABC, duration_s: float, frame_id: int, data: bytes) -> tuple[int, int]:
    """Send ``frame_id`` as fast as the bus takes it for ``duration_s``: (frames sent, sends
    refused). A full transmit queue is what a babbling node causes, so a refusal is counted and
    the babbling goes on."""
    msg = can.Message(arbitration_id=frame_id, is_extended_id=False, data=data)
    sent = refused = 0
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        for _ in range(100):  # the clock read costs more than a send on loopback
            try:
                bus.send(msg)
                sent += 1
            except can.CanError:
                refused += 1
                time.sleep(0.0001)
    return sent, refused


def _main(argv: list[str]) -> int:
    b = argparse.ArgumentParser(prog="python -m hil.inject.babble", description="a babbling node: one id at full speed")
    b.add_argument("--bus", required=True, help="bus spec (udp_multicast only inside a private network namespace)")
    b.add_argument("--duration", type=float, default=2.0, help="seconds (default 2)")
    b.add_argument("--id", default="0x000", help="11-bit id (default 0x000: it wins every arbitration on a real bus)")
    b.add_argument("--data", default="00" * 8, help="payload, hex (default 8 zero bytes)")
    args = b.parse_args(argv)
    from hil.bus.transport import open_bus, parse_bus_spec
    from hil.errors import HilError

    try:
        frame_id = int(args.id, 0)
        data = bytes.fromhex(args.data)
        if not 0 <= frame_id <= 0x7FF or len(data) > 8 or not args.duration > 0:
            raise ValueError
    except ValueError:
        print(f"babble: error: --id an 11-bit id, --data up to 8 bytes hex, --duration > 0; got {args.id} {args.data} {args.duration}",
              file=sys.stderr)
        return 2
    try:
        with open_bus(parse_bus_spec(args.bus)) as bus:
            print("READY", flush=True)
            sent, refused = babble(bus, args.duration, frame_id, data)
    except HilError as exc:
        print(f"babble: error: {exc}", file=sys.stderr)
        return 2
    print(f"BABBLE sent {sent} frames of 0x{frame_id:03X} in {args.duration:g} s ({sent / args.duration:.0f}/s), {refused} refused", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
