"""A brake ECU the rig does not start: ``hil brake-ecu --serve`` stands on the bus as a bench ECU
would, run after run, and ``hil test --ecu external`` runs a spec's ECU checks against it
(``hil run --brakes external`` each). In lockstep the verdicts and the metrics are those of the
same spec with the rig's own emulated ECU, exactly; without an ECU on the bus the run says
whom it waited for.

Run as a script, this file does the bus part inside the private namespace the test made
(python tests/test_external_ecu.py bench SPEC OUT).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.bus, pytest.mark.slow]

HIL = [sys.executable, "-m", "hil.cli"]


def bench(spec: str, out: str, bus: str = "udp_multicast") -> dict:
    """A serving ECU, the spec against it, the ECU stopped by SIGTERM; then a run with no ECU
    (lockstep, on ``bus``: udp_multicast here, socketcan:vcan0 in the vcan tier)."""
    out_dir = Path(out)
    ecu = subprocess.Popen([*HIL, "brake-ecu", "--serve", "--bus", bus, "--mode", "lockstep", "--scenario",
                            "paper-0.9-0.3", "--out", str(out_dir / "ecu")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        ready = ecu.stdout.readline().strip()
        if ready != "READY":
            ecu.kill()
            return {"ready": ready, "ecu": list(ecu.communicate(timeout=30))}
        test = subprocess.run([*HIL, "test", spec, "--mode", "lockstep", "--bus", bus, "--ecu", "external", "--out",
                               str(out_dir / "external")], capture_output=True, text=True, timeout=600)  # fmt: skip
        ecu.send_signal(signal.SIGTERM)
        ecu_out = ecu.communicate(timeout=30)
    finally:
        if ecu.poll() is None:
            ecu.kill()
    # the plant, not the controller, says why: a controller that hears the plant waiting leaves
    # the start to it (it once gave up first, on its own clock, on a loaded host)
    alone = subprocess.run([*HIL, "run", "--mode", "lockstep", "--bus", bus, "--brakes", "external", "--startup-timeout", "3",
                            "--duration", "1", "--out", str(out_dir / "alone")], capture_output=True, text=True, timeout=300)  # fmt: skip
    return {"ready": ready, "test_rc": test.returncode, "test": [test.stdout, test.stderr], "ecu_rc": ecu.returncode,
            "ecu": list(ecu_out), "alone_rc": alone.returncode, "alone": [alone.stdout, alone.stderr]}  # fmt: skip


def ecu_spec(tmp_path) -> Path:
    """Two checks whose brakes are the ECU's, on two runways, 4-5 s each."""
    from tests.conftest import short_scenario

    spec = tmp_path / "ecu.toml"
    spec.write_text(f'''name = "ecu"
controller = "lqr"
[[requirement]]
id = "E-1"
text = "the ECU's torques keep the runway, two runways"
  [[requirement.check]]
  scenario = "{short_scenario(tmp_path, 5.0).name}"
  brakes = "ecu"
  expect = ["left_runway == false"]
  bus = ["BRAKE_STATUS", "BRAKE_TORQUE_CMD"]
  [[requirement.check]]
  scenario = "{short_scenario(tmp_path, 4.0, **{"surface.mu_right": 0.7}).name}"
  brakes = "ecu"
  expect = ["left_runway == false"]
''')
    return spec


def check_bench(res: dict, out: Path) -> None:
    """What a bench with a serving ECU must show, wherever it ran."""
    assert res["ready"] == "READY", f"the serving ECU did not start: {res['ecu']}"
    said = f"hil test exit {res['test_rc']}\n{res['test'][0][-2500:]}\n{res['test'][1][-1500:]}\necu: {res['ecu'][1][-1500:]}"
    assert res["test_rc"] == 0, said
    assert res["ecu_rc"] == 0 and "run 2 ended after" in res["ecu"][1], said  # SIGTERM ends a serving ECU cleanly
    assert json.loads((out / "ecu" / "becu.json").read_text())["runs_served"] == 2, said
    # no ECU on the bus: the run does not start, and says whom it waited for
    assert res["alone_rc"] == 1 and "nothing heard from the brake ECU" in res["alone"][1], res["alone"][1][-2000:]


def test_a_spec_runs_against_an_ecu_on_the_bus_as_against_the_emulated_one(tmp_path):
    from hil.bus.netns import run_in_private_netns
    from tests.conftest import hil
    spec = ecu_spec(tmp_path)
    out = tmp_path / "out"
    p = run_in_private_netns([sys.executable, __file__, "bench", str(spec), str(out)], capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    check_bench(json.loads(p.stdout.strip().splitlines()[-1]), out)

    emulated = hil("test", str(spec), "--mode", "lockstep", "--out", str(tmp_path / "emulated"), timeout=600)
    assert emulated.returncode == 0, emulated.stdout[-2000:]
    ext, emu = (json.loads((tmp_path / d / "verdicts.json").read_text()) for d in ("out/external", "emulated"))
    assert ext["counts"] == emu["counts"] == {"pass": 2, "fail": 0, "error": 0, "skipped": 0}, (ext["counts"], emu["counts"])
    for a, b in zip(ext["verdicts"], emu["verdicts"], strict=True):
        assert (a["brakes"], b["brakes"]) == ("external", "ecu"), (a["brakes"], b["brakes"])
        ma, mb = (json.loads((Path(v["folder"]) / "metrics.json").read_text()) for v in (a, b))
        from tests.metrics_equal import metrics_differ  # run as a script, this file imports no test module at the top
        diff = metrics_differ(ma, mb)
        assert not diff and ma["brakes"] == "external", f"{a['requirement']} check {a['check']}: the external ECU's run differs in {diff}"


if __name__ == "__main__":
    print(json.dumps(bench(*sys.argv[2:4])), flush=True)
