"""A real-time ``hil brake-ecu --serve`` on udp_multicast, started apart as a bench ECU is, for the
diagnostic tests' drivers (each runs inside a private namespace the test made)."""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
from pathlib import Path

HIL = [sys.executable, "-m", "hil.cli"]


@contextlib.contextmanager
def serving_ecu(out: Path, bus: str = "udp_multicast"):
    """The ECU's process and its first line (READY once its bus is open); SIGTERM and reaped at the end."""
    ecu = subprocess.Popen([*HIL, "brake-ecu", "--serve", "--bus", bus, "--mode", "realtime", "--scenario",
                            "paper-0.9-0.3", "--out", str(out / "ecu")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        yield ecu, ecu.stdout.readline().strip()
    finally:
        ecu.send_signal(signal.SIGTERM)
        try:
            ecu.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            ecu.kill()
            ecu.communicate()
