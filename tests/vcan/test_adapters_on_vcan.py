"""python-can's own bus options on the kernel's vcan0: ``hil check`` and ``hil record`` open it by
``-i socketcan -c vcan0 -b 500000``, and the recorder's MF4 holds the frames another process sent."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.conftest import hil, hil_start

pytestmark = pytest.mark.vcan


def test_pythoncans_options_open_vcan0_and_record_an_mf4(tmp_path):
    import asammdf

    out = tmp_path / "tap.mf4"
    # a long --duration, ended by SIGTERM below: the VM's sender takes its minute to start (TCG)
    rec = hil_start("record", "-i", "socketcan", "-c", "vcan0", "-b", "500000", "--until", "never", "--duration", "900", "--out", str(out))
    try:
        assert rec.stdout.readline().strip() == "READY"
        # asammdf hidden: python-can imports it for nothing here, a minute of the guest's time
        send = ("import sys; sys.modules['asammdf'] = None\nimport can; b = can.Bus(interface='socketcan', channel='vcan0')\n"
                "[b.send(can.Message(arbitration_id=0x7F0, data=bytes([i, 0, 0, 0, 0, 0, 0, 0]), is_extended_id=False)) for i in range(50)]\n"
                "b.shutdown()")  # fmt: skip
        subprocess.run([sys.executable, "-c", send], check=True, timeout=120)
        p = hil("check", "-i", "socketcan", "-c", "vcan0", "-b", "500000", "--duration", "0.5", timeout=300)
        assert "socketcan:vcan0,bitrate=500000, 0.5 s" in p.stdout, p.stdout[-800:] + p.stderr[-800:]
    finally:
        rec.terminate()
        rec.communicate(timeout=300)
    assert rec.returncode == 0 and out.exists(), rec.returncode
    frames = asammdf.MDF(str(out)).get("CAN_DataFrame.ID").samples
    assert list(frames).count(0x7F0) == 50, list(frames)[:10]
