"""A brake ECU written from docs/ecu.md alone (tests/outside_ecu: python-can and cantools, no
import of this project), started apart from ``hil run --brakes external --controller mpc`` on
paper-0.9-0.3, stops the aircraft where the rig's own ``hil brake-ecu`` standing apart in the
same set-up does: stop distance within 1 m and max |y| within 1 cm in real time, every metric
equal in lockstep. So the page is enough to build an ECU the rig takes as its own.

Run as a script, this file starts one ECU and the run inside the private namespace the test
made (python tests/test_outside_ecu.py pair OUT SCENARIO MODE ECU [BUS]; ... both OUT SCENARIO: with the
outside controller too; ... check REPORT: the ECU alone and hil check).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OUTSIDE_ECU = ROOT / "tests" / "outside_ecu" / "outside_ecu.py"
OUTSIDE_PD = ROOT / "examples" / "outside-controller" / "outside_pd.py"  # tests.test_outside_controller.OUTSIDE; run as a script, no package
DBC = ROOT / "dbc" / "aog.dbc"
HIL = [sys.executable, "-m", "hil.cli"]
ECUS = ("outside", "rig")  # the ECU from the page; the rig's own, hil brake-ecu, as a process apart
STOP_TOL_M, LATERAL_TOL_M = 1.0, 0.01  # the issue's

pytestmark = [pytest.mark.bus, pytest.mark.slow]


def ecu_command(ecu: str, out: str, scenario: str, mode: str, bus: str) -> list[str]:
    if ecu == "rig":
        return [*HIL, "brake-ecu", "--bus", bus, "--mode", mode, "--scenario", scenario, "--out", out + "-ecu"]
    interface, _, channel = bus.partition(":")
    # longer than the rig nodes' 300 s: in the vcan tier's micro-VM hil run takes minutes to bring its nodes up after this
    return [sys.executable, str(OUTSIDE_ECU), "--dbc", str(DBC), "--mode", mode, "--interface", interface,
            *(["--channel", channel] if channel else []), "--startup-timeout", "900"]  # fmt: skip


def start_ecu(command: list[str]) -> tuple[subprocess.Popen, str, dict | None]:
    """The ECU started, and its first line; with the result to return at once if that line is
    not READY (the ECU killed, what it said)."""
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ready = proc.stdout.readline().strip()
    if ready == "READY":
        return proc, ready, None
    proc.kill()
    return proc, ready, {"ready": ready, "ecu_rc": proc.wait(), "ecu": list(proc.communicate(timeout=30))}


def pair(out: str, scenario: str, mode: str, ecu: str, bus: str = "udp_multicast") -> dict:
    """The ECU first (its bus open, so none of the plant's frames is lost to it), then ``hil run
    --brakes external``, which meets it at the start barrier; what each said and its exit code."""
    proc, ready, failed = start_ecu(ecu_command(ecu, out, scenario, mode, bus))
    if failed:
        return failed
    try:
        run = subprocess.run([*HIL, "run", "--bus", bus, "--mode", mode, "--controller", "mpc", "--brakes", "external",
                              "--scenario", scenario, "--out", out],
                             capture_output=True, text=True, timeout=900)  # fmt: skip
        ecu_out = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    return {"ready": ready, "run_rc": run.returncode, "run": [run.stdout, run.stderr], "ecu_rc": proc.returncode,
            "ecu": list(ecu_out)}  # fmt: skip


def both_outside(out: str, scenario: str, bus: str = "udp_multicast", run_args: tuple[str, ...] = ()) -> dict:
    """The page's ECU and the outside controller (examples/outside-controller) both started apart
    from ``hil run --controller external --brakes external`` in lockstep: the rig gives only the
    plant and the recorder. One run for both outside nodes, which is what the slow vcan tier needs."""
    interface, _, channel = bus.partition(":")
    ecu, ready, failed = start_ecu(ecu_command("outside", out, scenario, "lockstep", bus))
    if failed:
        return failed
    procs = [ecu]
    try:
        run = subprocess.Popen([*HIL, "run", "--bus", bus, "--mode", "lockstep", "--controller", "external", "--brakes", "external",
                                "--scenario", scenario, "--out", out, *run_args],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
        ctrl = subprocess.Popen([sys.executable, str(OUTSIDE_PD), "--dbc", str(DBC), "--interface", interface,
                                 *(["--channel", channel] if channel else [])],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
        procs += [run, ctrl]
        run_out = run.communicate(timeout=1200)
        ctrl_out, ecu_out = ctrl.communicate(timeout=60), ecu.communicate(timeout=60)
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
    return {"ready": ready, "run_rc": run.returncode, "run": list(run_out), "ecu_rc": ecu.returncode, "ecu": list(ecu_out),
            "ctrl_rc": ctrl.returncode, "ctrl": list(ctrl_out)}  # fmt: skip


def assert_both_outside_equal_sil(res: dict, out: Path, scenario: str) -> dict:
    """``both_outside``'s run ended well and its metrics are those of ``hil sil`` with the same law
    and the rig's emulated ECU (``--brakes ecu``), exactly; the run's metrics."""
    from hil.config.scenario import load_scenario
    from hil.sil.loop import run_sil
    from tests.test_outside_controller import OUTSIDE, OUTSIDE_OWN

    assert res["ready"] == "READY", f"the page's ECU did not start: {res['ecu']}"
    said = (f"hil run exit {res['run_rc']}\n{res['run'][0][-2000:]}\n{res['run'][1][-2000:]}\necu: {res['ecu'][1][-1500:]}\n"
            f"controller: {res['ctrl'][1][-1500:]}")  # fmt: skip
    assert res["run_rc"] == 0 and res["ecu_rc"] == 0 and res["ctrl_rc"] == 0, said
    assert "frames answered" in res["ecu"][0] and "periods answered" in res["ctrl"][0], said
    bus = json.loads((out / "metrics.json").read_text())
    assert bus["status"] == "completed" and bus["controller"] == "external" and bus["brakes"] == "external", said
    plant = json.loads((out / "nodes" / "plant.json").read_text())
    sent = answered(res, out, "outside")
    assert sent == plant["periods"], (sent, plant["periods"])  # one answer a period
    sil = run_sil(load_scenario(scenario), f"{OUTSIDE}:OutsideLaw", brakes="ecu").metrics
    from tests.metrics_equal import metrics_differ  # run as a script, this file imports no test module at the top
    diff = metrics_differ(sil, bus, also=OUTSIDE_OWN)
    assert not diff, f"both outside nodes ({figures(bus)}) differ from hil sil --brakes ecu ({figures(sil)}) in {diff}"
    return bus


def check_alone(out: str, bus: str = "udp_multicast") -> dict:
    """The page's ECU powered alone, in real time, and ``hil check --messages BRAKE_STATUS`` beside
    it, as docs/ecu.md says to check a device; then SIGTERM, which must end it cleanly."""
    proc, ready, failed = start_ecu(ecu_command("outside", out, "paper-0.9-0.3", "realtime", bus))
    if failed:
        return failed
    try:
        check = subprocess.run([*HIL, "check", "--bus", bus, "--messages", "BRAKE_STATUS", "--duration", "3", "--json", out],
                               capture_output=True, text=True, timeout=300)  # fmt: skip
        proc.send_signal(signal.SIGTERM)
        ecu_out = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    return {"ready": ready, "check_rc": check.returncode, "check": [check.stdout, check.stderr], "ecu_rc": proc.returncode,
            "ecu": list(ecu_out)}  # fmt: skip


def run_pair(out: Path, scenario: str, mode: str, ecu: str) -> dict:
    """``pair`` on udp_multicast in a private namespace of its own. The run's metrics, after
    checking the run and the ECU ended well."""
    from hil.bus.netns import run_in_private_netns

    p = run_in_private_netns([sys.executable, __file__, "pair", str(out), scenario, mode, ecu], capture_output=True, text=True,
                             timeout=1200)  # fmt: skip
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads(p.stdout.strip().splitlines()[-1])
    assert res["ready"] == "READY", f"the {ecu} ECU did not start: {res['ecu']}"
    said = (f"{ecu} ECU, {mode}: hil run exit {res['run_rc']}\n{res['run'][0][-2000:]}\n{res['run'][1][-2000:]}\n"
            f"ecu: {res['ecu'][1][-1500:]}")  # fmt: skip
    assert res["run_rc"] == 0 and res["ecu_rc"] == 0, said
    if ecu == "outside":
        assert "frames answered" in res["ecu"][0], said
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "completed" and metrics["brakes"] == "external" and not metrics["left_runway"], said
    metrics["_answered"] = answered(res, out, ecu)
    plant = json.loads((out / "nodes" / "plant.json").read_text())
    # what the host did to the run, for a failure's message: in real time a frame held past the
    # plant's time-out puts a path in its safe default, which moves the stop
    metrics["_host"] = {k: plant.get(k) for k in ("command_timeouts", "deadline_misses")}
    return metrics


def answered(res: dict, out: Path, ecu: str) -> int:
    """BRAKE_STATUS frames the ECU sent in the run: its own summary line, or the rig ECU's becu.json (OUT-ecu)."""
    if ecu == "outside":
        return int(res["ecu"][0].split("outside-ecu: ")[1].split()[0])
    return json.loads((Path(f"{out}-ecu") / "becu.json").read_text())["periods"]


def figures(m: dict) -> str:
    stop = "not stopped" if m["stop_distance_m"] is None else f"stop {m['stop_distance_m']:.3f} m"  # a shortened run
    return f"{stop}, max |y| {m['max_abs_lateral_m'] * 1000:.2f} mm"


def assert_close(outside: dict, rig: dict, what: str) -> None:
    both = (f"{what}: outside ECU {figures(outside)} (host {outside.get('_host')}); "
            f"hil brake-ecu {figures(rig)} (host {rig.get('_host')})")  # fmt: skip
    assert abs(outside["stop_distance_m"] - rig["stop_distance_m"]) <= STOP_TOL_M, both
    assert abs(outside["max_abs_lateral_m"] - rig["max_abs_lateral_m"]) <= LATERAL_TOL_M, both


def assert_equal(outside: dict, rig: dict, what: str) -> None:
    """Lockstep: the same frames in the same order, so every metric the bus decides is equal."""
    from tests.metrics_equal import metrics_differ  # run as a script, this file imports no test module at the top
    diff = metrics_differ(outside, rig, also={"_host"})
    assert not diff, f"{what}: the outside ECU's run differs from hil brake-ecu's in {diff}"


@pytest.mark.parametrize("mode", ["lockstep", pytest.param("realtime", marks=pytest.mark.realtime)])
def test_an_ecu_from_the_page_brakes_as_the_rigs_own(tmp_path, mode):
    """The study's runway; in real time from 36 m/s (half the touchdown speed), a whole stop in
    18 s of the wall clock instead of 36: two of them, and nothing else may run meanwhile. Over
    15 s because the judged quantity is a whole stop's distance."""
    from tests.conftest import scenario_file

    scenario = "paper-0.9-0.3" if mode == "lockstep" else str(scenario_file(tmp_path, name="paper-36", **{"initial.speed_mps": 36.0}))
    runs = {ecu: run_pair(tmp_path / ecu, scenario, mode, ecu) for ecu in ECUS}
    outside, rig = runs["outside"], runs["rig"]
    print(f"{mode}: outside ECU {figures(outside)}; hil brake-ecu {figures(rig)}")
    assert_close(outside, rig, f"{Path(scenario).stem}, {mode}")
    plant = json.loads((tmp_path / "outside" / "nodes" / "plant.json").read_text())
    if mode == "lockstep":
        # one answer per period, for exactly the periods the plant ran
        counts = (outside["_answered"], rig["_answered"], plant["periods"])
        assert counts[0] == counts[1] == counts[2], counts
        assert_equal(outside, rig, "paper-0.9-0.3, lockstep")
    else:
        # on the wall clock the ECU sends every 10 ms from power-on, before and after the plant's periods
        assert outside["_answered"] >= 0.9 * plant["periods"], (outside["_answered"], plant["periods"])


def test_the_pages_ecu_and_the_outside_controller_together_give_sils_metrics(tmp_path):
    from hil.bus.netns import run_in_private_netns
    from tests.conftest import short_scenario

    scenario, out = str(short_scenario(tmp_path, 8.0)), tmp_path / "run"
    p = run_in_private_netns([sys.executable, __file__, "both", str(out), scenario], capture_output=True, text=True, timeout=1500)
    assert p.returncode == 0, p.stderr[-3000:]
    assert_both_outside_equal_sil(json.loads(p.stdout.strip().splitlines()[-1]), out, scenario)


@pytest.mark.realtime
def test_hil_check_finds_the_pages_ecu_healthy_on_its_own(tmp_path):
    from hil.bus.netns import run_in_private_netns

    report = tmp_path / "check.json"
    p = run_in_private_netns([sys.executable, __file__, "check", str(report)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads(p.stdout.strip().splitlines()[-1])
    said = f"hil check exit {res['check_rc']}\n{res['check'][0][-2000:]}\n{res['check'][1][-1500:]}\necu: {res['ecu']}"
    assert res["ready"] == "READY" and res["check_rc"] == 0, said
    # SIGTERM ends it cleanly, with its summary: in real time it sent from power-on, without commands
    assert res["ecu_rc"] == 0 and "frames answered (realtime)" in res["ecu"][0], said
    status = json.loads(report.read_text())["messages"]["BRAKE_STATUS"]
    assert status["ok"] and status["frames"] >= 250 and not status["problems"], status  # 3 s at 10 ms


if __name__ == "__main__":
    if sys.argv[1] == "check":
        print(json.dumps(check_alone(sys.argv[2])), flush=True)
    elif sys.argv[1] == "both":
        print(json.dumps(both_outside(*sys.argv[2:4])), flush=True)
    else:
        print(json.dumps(pair(*sys.argv[2:7])), flush=True)
