"""A broken DBC is one line on stderr naming the file, the message and the signal, exit 2, before
anything runs: ``hil sil --dbc BAD`` and ``hil run --dbc BAD`` (real child processes, the rig's
DBC broken by one text substitution each)."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from hil.bus.codec import RigCodec, load_codec
from hil.bus.dbc import DEFAULT_DBC
from hil.config.ranges import check_ranges
from hil.config.scenario import load_scenario
from hil.errors import ConfigError
from tests.conftest import hil_start

AOG = DEFAULT_DBC.read_text()
SCENARIO = "paper-0.9-0.3"


def without_message(text: str, frame_id: int) -> str:
    """The DBC with one message removed: its BO_ block and every line that refers to its id."""
    out, skipping = [], False
    for line in text.splitlines():
        if line.startswith(f"BO_ {frame_id} "):
            skipping = True
            continue
        if skipping and line.startswith(" SG_ "):
            continue
        skipping = False
        if re.search(rf"\b(BO_|SG_) {frame_id}\b", line) or line.startswith(f"VAL_ {frame_id} "):
            continue
        out.append(line)
    return "\n".join(out) + "\n"


# case: (substitutions (old, new) made once each, words the line must hold: message, signal, value)
CASES = {
    "scale 0": ([("SG_ LeftBrakeTorqueCmd : 0|16@1+ (2,0)", "SG_ LeftBrakeTorqueCmd : 0|16@1+ (0,0)")],
                ("BRAKE_TORQUE_CMD", "LeftBrakeTorqueCmd", "non-zero scale", "got 0")),
    "scale inf": ([("SG_ YawRate : 0|16@1- (0.0001,0)", "SG_ YawRate : 0|16@1- (1e400,0)")],
                  ("INERTIAL", "YawRate", "finite, non-zero scale", "got inf")),
    "offset inf": ([("SG_ LateralPosition : 0|16@1- (0.001,0)", "SG_ LateralPosition : 0|16@1- (0.001,-1e400)")],
                   ("RUNWAY_POSITION", "LateralPosition", "finite offset", "got -inf")),
    "range beyond the bits": ([("[-32.768|32.767] \"m\" CTRL", "[-40|40] \"m\" CTRL")],
                              ("RUNWAY_POSITION", "LateralPosition", "raw bits can hold", "[-32.768, 32.767]", "[-40|40]")),
    "unsigned range below 0": ([("SG_ GroundSpeed : 32|16@1+ (0.01,0) [0|655.35]", "SG_ GroundSpeed : 32|16@1+ (0.01,0) [-1|655.35]")],
                               ("RUNWAY_POSITION", "GroundSpeed", "raw bits can hold", "[-1|655.35]")),
    "minimum above maximum": ([("SG_ SimTime : 0|24@1+ (0.001,0) [0|16777.215]", "SG_ SimTime : 0|24@1+ (0.001,0) [16777.215|0]")],
                              ("PLANT_STATUS", "SimTime", "minimum <= maximum", "[16777.2|0]")),
    "enum too narrow": ([("SG_ Phase : 24|4@1+ (1,0) [0|6]", "SG_ Phase : 24|4@1+ (1,0) [0|3]")],
                        ("PLANT_STATUS", "Phase", "reaching 6", "INIT..ABORTED", "[0|3]")),
    "counter range": ([("SG_ RudderCmdCounter : 48|4@1+ (1,0) [0|15]", "SG_ RudderCmdCounter : 48|4@1+ (1,0) [0|7]")],
                      ("RUDDER_CMD", "RudderCmdCounter", "[0, 15]", "[0|7]")),
    "crc scaled": ([("SG_ InertialCrc : 56|8@1+ (1,0) [0|255]", "SG_ InertialCrc : 56|8@1+ (2,0) [0|510]")],
                   ("INERTIAL", "InertialCrc", "factor 1", "(2,0)")),
    "signal missing": ([("SG_ RudderAngleCmd :", "SG_ RudderAngle :"), ("CM_ SG_ 528 RudderAngleCmd", "CM_ SG_ 528 RudderAngle")],
                       ("RUDDER_CMD", "RudderAngleCmd", "a signal the rig sends", "no such signal")),
    "DLC too short": ([("BO_ 272 WHEEL_SPEEDS: 8 PLANT", "BO_ 272 WHEEL_SPEEDS: 6 PLANT")],
                      ("WHEEL_SPEEDS", "WheelSpeedsCounter", "6 bytes", "bits 48..51")),
    "DLC too long": ([("BO_ 560 CTRL_STATUS: 8 CTRL", "BO_ 560 CTRL_STATUS: 12 CTRL")],
                     ("CTRL_STATUS", "8-byte (DLC 8)", "length=12")),
    "cycle time missing": ([('BA_ "GenMsgCycleTime" BO_ 544 10;\n', "")],
                           ("BRAKE_TORQUE_CMD", "GenMsgCycleTime", "positive cycle time", "got None")),
    "data id missing": ([('BA_ "E2EDataId" BO_ 784 3344;\n', "")],
                        ("BRAKE_STATUS", "E2EDataId", "0..65535", "got None")),
    "wrong sender": ([("BO_ 528 RUDDER_CMD: 8 CTRL", "BO_ 528 RUDDER_CMD: 8 BECU")],
                     ("RUDDER_CMD", "sender", "CTRL", "BECU")),
    "brake torque too narrow for the aircraft": ([("SG_ LeftBrakeTorqueCmd : 0|16@1+ (2,0) [0|131070]",
                                                   "SG_ LeftBrakeTorqueCmd : 0|16@1+ (2,0) [0|60000]")],
                                                 ("BRAKE_TORQUE_CMD", "LeftBrakeTorqueCmd", "reaching 90000 N*m",
                                                  "max brake torque", "[0|60000] N*m")),
    "applied torque too narrow": ([("SG_ RightBrakeTorqueApplied : 16|16@1+ (2,0) [0|131070]",
                                    "SG_ RightBrakeTorqueApplied : 16|16@1+ (2,0) [0|50000]")],
                                  ("BRAKE_STATUS", "RightBrakeTorqueApplied", "reaching 90000 N*m", "[0|50000]")),
    "rudder too narrow": ([("[-32.768|32.767] \"deg\" PLANT", "[-10|10] \"deg\" PLANT")],
                          ("RUDDER_CMD", "RudderAngleCmd", "reaching -20 deg", "[-10|10] deg")),
    "lateral position too narrow for the runway": ([("[-32.768|32.767] \"m\" CTRL", "[-5|5] \"m\" CTRL")],
                                                   ("RUNWAY_POSITION", "LateralPosition", "reaching -12 m", "runway.width_m / 2", "[-5|5] m")),
}  # fmt: skip


def broken(tmp_path: Path, case: str) -> Path:
    text = AOG
    for old, new in CASES[case][0]:
        assert text.count(old) == 1, f"{case}: {old!r} is not once in dbc/aog.dbc"
        text = text.replace(old, new)
    path = tmp_path / f"{case.replace(' ', '_')}.dbc"
    path.write_text(text)
    return path


def hil_both(*variants: list[str]) -> list[subprocess.CompletedProcess]:
    """Each command line as ``hil ...``, the processes side by side (2 cores)."""
    procs = [hil_start(*argv) for argv in variants]
    out = []
    for argv, p in zip(variants, procs, strict=True):
        stdout, stderr = p.communicate(timeout=120)
        out.append(subprocess.CompletedProcess(argv, p.returncode, stdout, stderr))
    return out


def assert_one_line(p: subprocess.CompletedProcess, path: Path, words: tuple[str, ...], command: str) -> str:
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, f"{command}: exit {p.returncode}, stderr:\n{p.stderr}"
    assert len(lines) == 1 and "Traceback" not in p.stderr, f"{command}: not one line:\n{p.stderr}"
    line = lines[0]
    assert line.startswith(f"hil {command}: error: {path}: "), line
    missing = [w for w in words if w not in line]
    assert not missing, f"{command}: {missing} not in: {line}"
    return line


@pytest.mark.parametrize("case", list(CASES))
def test_a_broken_dbc_is_one_line_naming_file_message_and_signal(tmp_path, case):
    path = broken(tmp_path, case)
    words = CASES[case][1]
    sil_out, run_out = tmp_path / "sil", tmp_path / "run"
    sil, run = hil_both(
        ["sil", "--dbc", str(path), "--scenario", SCENARIO, "--controller", "lqr", "--no-plot", "--out", str(sil_out)],
        ["run", "--dbc", str(path), "--scenario", SCENARIO, "--controller", "lqr", "--bus", "udp_multicast", "--out", str(run_out)],
    )
    assert_one_line(sil, path, words, "sil")
    assert_one_line(run, path, words, "run")
    assert not (sil_out / "metrics.json").exists()
    # no node process started: none wrote its log, its stats or the bus log
    for left in ("logs", "nodes", "bus.log"):
        assert not (run_out / left).exists(), f"hil run left {run_out / left}"


def test_the_rigs_dbc_and_the_example_map_pass_every_check():
    scenario = load_scenario(SCENARIO)
    check_ranges(load_codec(), scenario)
    check_ranges(load_codec(None, DEFAULT_DBC.parent / "examples" / "supplier_ecu.toml"), scenario)


def test_a_missing_rig_message_is_named_with_the_file(tmp_path):
    for fid, name in ((784, "BRAKE_STATUS"), (304, "RUNWAY_POSITION")):
        path = tmp_path / f"no_{name}.dbc"
        path.write_text(without_message(AOG, fid))
        assert f"BO_ {fid} " not in path.read_text()
        with pytest.raises(ConfigError) as info:
            load_codec(path)
        text = str(info.value)
        assert text.startswith(f"{path}: {name}: expected a message the rig uses") and "no such message" in text, text


def test_a_missing_message_through_the_cli(tmp_path):
    path = tmp_path / "no_brake_status.dbc"
    path.write_text(without_message(AOG, 784))
    (p,) = hil_both(["sil", "--dbc", str(path), "--scenario", SCENARIO, "--out", str(tmp_path / "o")])
    assert_one_line(p, path, ("BRAKE_STATUS", "a message the rig uses"), "sil")


def test_scale_0_no_longer_reaches_the_plant(tmp_path):
    # before: the DBC loaded, and the first encode divided by zero in the plant
    path = broken(tmp_path, "scale 0")
    with pytest.raises(ConfigError) as info:
        RigCodec(path)
    assert (info.value.source, info.value.key) == (str(path), "BRAKE_TORQUE_CMD: LeftBrakeTorqueCmd"), str(info.value)


def test_a_supplier_dbc_error_names_the_supplier_file_and_its_names(tmp_path):
    examples = DEFAULT_DBC.parent / "examples"
    dbc = (examples / "supplier_ecu.dbc").read_text()
    old = "SG_ TrqCmd_L : 0|16@1+ (4,0) [0|262140]"
    assert dbc.count(old) == 1
    (tmp_path / "supplier_ecu.toml").write_text((examples / "supplier_ecu.toml").read_text())
    # the map demands the rig's range; narrow the rig's DBC to the supplier's 60 kN m and the
    # scenario check names the supplier's signal, in its file, beside the rig's names
    rig = tmp_path / "narrow.dbc"
    rig.write_text(AOG.replace("SG_ LeftBrakeTorqueCmd : 0|16@1+ (2,0) [0|131070]", "SG_ LeftBrakeTorqueCmd : 0|16@1+ (2,0) [0|60000]"))
    (tmp_path / "supplier_ecu.dbc").write_text(dbc.replace(old, "SG_ TrqCmd_L : 0|16@1+ (4,0) [0|60000]"))
    codec = load_codec(rig, tmp_path / "supplier_ecu.toml")
    with pytest.raises(ConfigError) as info:
        check_ranges(codec, load_scenario(SCENARIO))
    text = str(info.value)
    assert text.startswith(f"{(tmp_path / 'supplier_ecu.dbc').resolve()}: BSCU_CMD: TrqCmd_L (the rig's BRAKE_TORQUE_CMD.LeftBrakeTorqueCmd)"), text
    assert "reaching 90000 Nm" in text and "[0|60000] Nm" in text, text
