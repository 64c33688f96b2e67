"""Diagnostics never cost the brake ECU's cycle: BRAKE_STATUS as ``hil check`` measures it (period
jitter p99, frames over 1.5 cycles apart) from a real-time ``hil brake-ecu --serve``, twice
without a tester and once with one sending TesterPresent and ReadDTCInformation 0x02 as fast as
the ECU answers, at least every 10 ms. With the tester the figures must lie within the noise of
the two runs without.

Run as a script, this file does the bus part inside the private namespace the test made
(python tests/diag/test_diag_timing.py OUT).
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

if __name__ == "__main__":  # run as a script inside the namespace: the checkout on the path for tests.*
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

pytestmark = [pytest.mark.bus, pytest.mark.realtime]

HIL = [sys.executable, "-m", "hil.cli"]
CHECK_S = 3.0


def _check(out: Path, name: str) -> dict:
    js = out / f"{name}.json"
    p = subprocess.run([*HIL, "check", "--bus", "udp_multicast", "--messages", "BRAKE_STATUS", "--duration", str(CHECK_S),
                        "--json", str(js)], capture_output=True, text=True, timeout=120)  # fmt: skip
    m = json.loads(js.read_text())["messages"]["BRAKE_STATUS"] if js.exists() else {}
    return {"rc": p.returncode, "p99_ms": m.get("jitter_p99_ms"), "late": m.get("late_frames"), "frames": m.get("frames"),
            "err": p.stderr[-400:]}  # fmt: skip


def _poll(stop: threading.Event, counts: dict) -> None:
    from hil.bus.transport import open_bus, parse_bus_spec
    from hil.diag.client import DiagError, Tester
    from hil.diag.description import load_description

    with open_bus(parse_bus_spec("udp_multicast")) as bus, Tester(bus, load_description()) as t:
        while not stop.is_set():
            due = time.monotonic() + 0.01
            try:
                t.tester_present()
                t.dtcs(0x08, snapshots=False)
                counts["requests"] += 2
            except DiagError as exc:
                counts["errors"].append(str(exc))
            time.sleep(max(0.0, due - time.monotonic()))


def measure(out: Path) -> dict:
    from tests.diag.serving import serving_ecu

    res: dict = {}
    with serving_ecu(out) as (_, ready):
        res["ready"] = ready
        res["quiet_a"] = _check(out, "quiet_a")
        stop, counts = threading.Event(), {"requests": 0, "errors": []}
        tester = threading.Thread(target=_poll, args=(stop, counts), daemon=True)
        tester.start()
        time.sleep(0.5)  # the tester under way before the window opens
        t0 = time.monotonic()
        res["tester"] = _check(out, "tester")
        took = time.monotonic() - t0
        stop.set()
        tester.join(timeout=10)
        res["requests_per_s"] = counts["requests"] / (took + 0.5)
        res["tester_errors"] = counts["errors"][:5]
        res["quiet_b"] = _check(out, "quiet_b")
    becu = out / "ecu" / "becu.json"
    res["uds_requests"] = json.loads(becu.read_text()).get("uds_requests") if becu.exists() else None
    return res


def test_a_tester_polling_every_10_ms_leaves_brake_status_on_its_cycle(tmp_path):
    """About 15 s: three 3 s windows of hil check on one serving ECU, each hil check a process."""
    from hil.bus.netns import run_in_private_netns

    p = run_in_private_netns([sys.executable, __file__, str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads(p.stdout.strip().splitlines()[-1])
    a, b, t = res["quiet_a"], res["quiet_b"], res["tester"]
    said = (f"BRAKE_STATUS p99 jitter {a['p99_ms']} / {b['p99_ms']} ms without a tester, {t['p99_ms']} ms with one at "
            f"{res['requests_per_s']:.0f} requests/s; frames over 1.5 cycles apart {a['late']} / {b['late']}, {t['late']} with")  # fmt: skip
    print("\n" + said)
    assert res["ready"] == "READY" and all(x["rc"] == 0 for x in (a, b, t)), res
    # two requests every 10 ms (200/s) asked, each answered in turn, so the rate is the host's: the
    # guard is that the ECU served more than one request per BRAKE_STATUS period, not the host's
    # speed (a slow hour gave 147/s where 163/s is usual)
    assert res["requests_per_s"] >= 110 and not res["tester_errors"], res
    assert res["uds_requests"] >= 0.9 * res["requests_per_s"] * CHECK_S, res  # the ECU answered them all (its own count)
    noise = abs(a["p99_ms"] - b["p99_ms"])
    assert abs(t["p99_ms"] - (a["p99_ms"] + b["p99_ms"]) / 2) <= 3 * noise + 1.0, said
    assert t["late"] <= max(a["late"], b["late"]) + 2, said


if __name__ == "__main__":
    print(json.dumps(measure(Path(sys.argv[1]))), flush=True)
