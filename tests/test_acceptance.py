"""``hil test``: a spec's one-line errors, predicates judged on metrics and on time series in
a window, the example spec of 12 requirements (one failing on purpose) with its JUnit XML read
back by junitparser, and the same spec's bus checks in lockstep."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys

import pytest
from junitparser import Failure, JUnitXml, Properties, Skipped

from hil.acceptance.judge import judge_metric, judge_series
from hil.config.spec import parse_predicate, parse_spec
from hil.errors import ConfigError
from tests.conftest import REPO, hil, short_scenario

EXAMPLE = REPO / "examples" / "specs" / "lateral-acceptance.toml"
SAFE = "CTRL_STATUS.Mode == SAFE within 80 ms of WHEEL_SPEEDS stopping"


@pytest.mark.parametrize("text, series, key", [
    ("max_abs_lateral_m < 3", False, None),
    ("abs(y_m) <= 1.0 for t_s >= 15", True, (15.0, math.inf)),
    ("speed_mps >= 0 for 2 <= t_s <= 4.5", True, (2.0, 4.5)),
    ("left_runway == false", False, None),
])  # fmt: skip
def test_predicates_parse(text, series, key):
    p = parse_predicate(text, "spec.toml", "k", series=series)
    assert p.text == text and (key is None or p.window == key), p


@pytest.mark.parametrize("text, series", [("max_abs_lateral_m <= three", False), ("import os", False), ("abs(y_m) <= 1", False),
                                          ("y_m <= 1 for t_s >= 1", False), ("y_m <= 1 for 1 <= t_s >= 2", True)])  # fmt: skip
def test_a_bad_predicate_is_one_error_naming_it(text, series):
    with pytest.raises(ConfigError, match=r"^spec.toml: k: expected QUANTITY OP VALUE|^spec.toml: k: expected a window"):
        parse_predicate(text, "spec.toml", "k", series=series)


def test_series_predicates_judge_the_worst_sample_in_the_window():
    series = {"t_s": [0.0, 1.0, 2.0, 3.0], "y_m": [5.0, -0.4, 0.9, -0.2]}
    later = judge_series(parse_predicate("abs(y_m) <= 1.0 for t_s >= 1", "s", "k", True), series)
    assert later.passed and later.measured == 0.9 and later.at_t_s == 2.0, later
    whole = judge_series(parse_predicate("abs(y_m) <= 1.0", "s", "k", True), series)
    assert not whole.passed and whole.line() == "abs(y_m) = 5 m at t = 0.00 s, limit <= 1 m", whole.line()
    none = judge_metric(parse_predicate("stop_distance_m <= 10", "s", "k", False), {"stop_distance_m": None})
    assert not none.passed and "no value" in none.line(), none


@pytest.mark.parametrize("data, key", [
    ({"requirement": []}, "requirement"),
    ({"requirement": [{"id": "R1", "check": [{"scenario": "paper-0.9-0.3", "expect": ["x <"]}]}]}, "R1.check[1].expect"),
    ({"requirement": [{"id": "R1", "check": [{"scenario": "paper-0.9-0.3"}]}]}, "R1.check[1]"),
    ({"requirement": [{"id": "R1", "check": [{"scenario": "paper-0.9-0.3", "expect": ["a < 1"], "modes": ["hil"]}]}]}, "R1.check[1].modes"),
    ({"requirement": [{"id": "R1", "check": [{"scenario": "paper-0.9-0.3", "expect": ["a < 1"], "controller": "nope"}]}]},
     "R1.check[1].controller"),
    ({"requirement": [{"id": "R1", "check": [{"scenario": "paper-0.9-0.3", "expect": ["left_runway == false"]}]},
                      {"id": "R1", "check": []}]}, "requirement[1].id"),
    ({"requirements": []}, "requirements"),
    ({"requirement": [{"id": "R1", "check": [{"scenario": "paper-0.9-0.3", "bus": ["all"], "modes": ["sil"]}]}]}, "R1.check[1].modes"),
    ({"requirement": [{"id": "R1", "check": [{"scenario": "paper-0.9-0.3", "expect": ["a < 1"], "controller": "none",
                                              "study_brakes": True}]}]}, "R1.check[1].study_brakes"),
    ({"requirement": [{"id": "R1", "check": [{"scenario": "paper-0.9-0.3", "expect": ["a < 1"], "controller": "lqr",
                                              "study_brakes": True, "modes": ["lockstep"]}]}]}, "R1.check[1].modes"),
    ({"requirement": [{"id": "R1", "check": [{"scenario": "paper-0.9-0.3", "fault": "loss-5pct", "expect": ["a < 1"]}]}]}, "R1.check[1]"),
    ({"requirement": [{"id": "R1", "check": [{"fault": "loss-50pct", "expect": ["passed == true"]}]}]}, "R1.check[1].fault"),
    ({"requirement": [{"id": "R1", "check": [{"fault": "loss-5pct", "expect": ["passed == true"], "modes": ["realtime"]}]}]},
     "R1.check[1].modes"),
    ({"requirement": [{"id": "R1", "check": [{"fault": "loss-5pct", "react": [SAFE]}]}]}, "R1.check[1].react"),
    ({"requirement": [{"id": "R1", "check": [{"scenario": "paper-0.9-0.3", "react": [SAFE], "modes": ["lockstep"]}]}]},
     "R1.check[1].modes"),
    ({"requirement": [{"id": "R1", "check": [{"campaign": "example", "controller": "none", "expect": ["a < 1"]}]}]},
     "R1.check[1].controller"),
    ({"requirement": [{"id": "R1", "check": [{"campaign": "example", "over": ["y_m < 1"]}]}]}, "R1.check[1].over"),
    ({"requirement": [{"id": "R1", "check": [{"campaign": "example", "expect": ["a < 1"], "set": {"x.y": 1}}]}]}, "R1.check[1].set"),
])  # fmt: skip
def test_a_bad_spec_names_the_key(data, key):
    with pytest.raises(ConfigError, match=rf"^spec.toml: {re.escape(key)}: expected"):
        parse_spec(data, "spec.toml")


def test_only_cuts_the_spec_to_its_requirements_and_refuses_an_unknown_id(tmp_path):
    from hil.commands.test import only
    from hil.config.spec import load_spec

    spec = load_spec(EXAMPLE)
    assert [r.id for r in only(spec, "REQ-3, REQ-1").requirements] == ["REQ-1", "REQ-3"]
    with pytest.raises(ConfigError, match=r"^--only: only: expected requirement ids of .*lateral-acceptance.toml \(REQ-1, REQ-2"):
        only(spec, "REQ-1,REQ-99")


def test_a_bad_spec_file_is_one_line_exit_2_and_runs_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[[requirement]]\nid = "R1"\n[[requirement.check]]\nscenario = "paper-0.9-0.3"\nexpect = ["max_abs_lateral_m <= x"]\n')
    p = hil("test", str(bad), "--out", str(tmp_path / "out"), timeout=120)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and f"{bad}: R1.check[1].expect: expected" in lines[0], p.stderr
    assert not (tmp_path / "out").exists()


_CHECK = '[[requirement]]\nid = "B-1"\ntext = "t"\n[[requirement.check]]\n'
SPEC_MISTAKES = [  # (the check's lines, the key the message names, words it says): issue 31's table
    ('scenario = "paper-0.9-0.3"\nset = { "initial.lateral_ofset_m" = 1.0 }\nexpect = ["left_runway == false"]',
     'B-1.check[1].set."initial.lateral_ofset_m"', "one of: speed_mps, lateral_offset_m"),
    ('scenario = "paper-0.9-0.3"\nset = { "initial.lateral_offset_m" = 1e9 }\nexpect = ["left_runway == false"]',
     'B-1.check[1].set."initial.lateral_offset_m"', "both main gears on the runway"),
    ('scenario = "paper-0.9-0.3"\nexpect = ["max_abs_lateral <= 3.0"]', "B-1.check[1].expect", "did you mean max_abs_lateral_m"),
    ('scenario = "paper-0.9-0.3"\nexpect = ["left_runway == false"]\nover = ["abs(y) <= 1.0"]', "B-1.check[1].over",
     "did you mean y_m"),
    ('scenario = "paper-0.9-0.3"\nreact = ["CTRL_STATUS.Mode == SAFE within 80 ms of WHEEL_SPEED stopping"]',
     "B-1.check[1].react", "a message of the DBC"),
    ('scenario = "paper-0.9-0.3"\nexpect = ["left_runway == false"]\nbus = ["RUDDER_COMMAND"]', "B-1.check[1].bus",
     "a message of the DBC"),
    ('fault = "sensor-stop-11s"\nexpect = ["passed == true"]', "B-1.check[1].fault", "a case of hil faults"),
    ('fault = "sensor-stop-10s"\nexpect = ["reaction_ms <= 80"]', "B-1.check[1].expect", "did you mean reaction_s"),
    ('campaign = "no-such.toml"\nexpect = ["left_runway == false"]', "B-1.check[1].campaign", "no-such.toml: no such file"),
    ('scenario = "paper-0.9-0.3"\ncontroller = "laws/pd.py:PdLaw"\nexpect = ["left_runway == false"]',
     "B-1.check[1].controller", "laws/pd.py"),
    ('scenario = "runways/wet.toml"\nexpect = ["left_runway == false"]', "B-1.check[1].scenario", "runways/wet.toml"),
]  # fmt: skip


@pytest.mark.parametrize("check, key, words", SPEC_MISTAKES)
def test_a_spec_mistake_is_the_specs_error_naming_its_file_requirement_and_key(tmp_path, check, key, words):
    from hil.config.spec import load_spec

    spec = tmp_path / "spec.toml"
    spec.write_text(_CHECK + check + "\n")
    with pytest.raises(ConfigError) as err:
        load_spec(spec)
    said = str(err.value)
    assert said.startswith(f"{spec}: {key}: expected") and words in said, said


def test_a_set_typo_stops_hil_test_before_it_writes_anything(tmp_path):
    """Once it named a file the rig generated and left the output folder behind, with its lock."""
    spec = tmp_path / "spec.toml"
    spec.write_text(_CHECK + SPEC_MISTAKES[0][0] + "\n")
    p = hil("test", str(spec), "--out", str(tmp_path / "ob"), timeout=120)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and f'{spec}: B-1.check[1].set."initial.lateral_ofset_m"' in lines[0], p.stderr
    assert not (tmp_path / "ob").exists(), sorted((tmp_path / "ob").rglob("*"))


def test_every_path_in_a_spec_is_read_from_the_specs_folder(tmp_path, monkeypatch):
    """A scenario, a campaign and a controller file beside the spec, read from another folder."""
    from hil.config.spec import load_spec

    (tmp_path / "laws").mkdir()
    (tmp_path / "laws" / "law.py").write_text((REPO / "examples" / "controller-template" / "src" / "template_pd" /
                                               "law.py").read_text())  # fmt: skip
    short_scenario(tmp_path, 2.0)
    spec = tmp_path / "spec.toml"
    spec.write_text(_CHECK + 'scenario = "short2.toml"\ncontroller = "laws/law.py:PdLaw"\nexpect = ["left_runway == false"]\n')
    monkeypatch.chdir(REPO)  # anywhere but the spec's folder
    (check,) = load_spec(spec).requirements[0].checks
    assert check.scenario == str(tmp_path / "short2.toml"), check.scenario
    assert check.controller == f"{tmp_path / 'laws' / 'law.py'}:PdLaw" and check.controller_name == "template-pd", check


@pytest.fixture(scope="module")
def example_spec(tmp_path_factory):
    """``hil test`` of the example spec, once for the tests that judge it: (its folder, its
    JUnit file, the completed process)."""
    tmp = tmp_path_factory.mktemp("example")
    out, junit = tmp / "out", tmp / "junit.xml"
    p = hil("test", str(EXAMPLE), "--out", str(out), "--junit", str(junit), "--dask", "local:1", timeout=900)
    return out, junit, p


@pytest.mark.slow
def test_the_example_spec_gives_verdicts_junit_and_a_report(example_spec):
    out, junit, p = example_spec
    assert p.returncode == 1, f"exit {p.returncode}: REQ-11 fails on purpose\n{p.stdout[-3000:]}\n{p.stderr[-2000:]}"
    xml = JUnitXml.fromfile(str(junit))
    assert (xml.tests, xml.failures, xml.errors, xml.skipped) == (15, 1, 0, 2), (xml.tests, xml.failures, xml.errors, xml.skipped)
    cases = {c.name: c for suite in xml for c in suite}
    failed = [c for c in cases.values() if any(isinstance(r, Failure) for r in c.result)]
    assert [c.name for c in failed] == ["REQ-11 check 1 (sil)"], [c.name for c in failed]
    message = next(r for r in failed[0].result if isinstance(r, Failure)).message
    assert message.startswith("stop_distance_m = 1309") and message.endswith(" m, limit <= 1000 m"), message
    props = {p.name: p.value for p in failed[0].child(Properties)}
    assert props["requirement"] == "REQ-11" and props["scenario"] == "paper-0.9-0.3", props
    skipped = cases["REQ-12 check 1 (sil)"]
    assert any(isinstance(r, Skipped) and "lockstep, realtime only" in r.message for r in skipped.result), skipped.result
    doc = json.loads((out / "verdicts.json").read_text())
    assert doc["counts"] == {"pass": 12, "fail": 1, "error": 0, "skipped": 2}, doc["counts"]
    campaign = next(v for v in doc["verdicts"] if v["requirement"] == "REQ-13")
    decel = next(j for j in campaign["judged"] if j["predicate"] == "mean_decel_mps2 >= 1.3")
    assert decel["case"].count("=") == 4 and 1.3 <= decel["measured"] < 1.9, decel  # the worst of 27 cases, named by its values
    assert len(list((out / "checks" / "REQ-13-1" / "cases").glob("*.json"))) == 27
    page = (out / "report.html").read_text()
    assert page.count("<tr class='pass'>") == 12 and "<tr class='fail'>" in page and "checks/REQ-11-1/plot.png" in page
    assert (out / "checks" / "REQ-11-1" / "plot.png").exists() and (out / "report.md").exists()


@pytest.mark.slow
def test_the_rigs_own_claims_pass_as_the_builtin_acceptance_spec(tmp_path):
    """``hil test acceptance``: the study's results and the envelope's, stated as requirements."""
    out = tmp_path / "out"
    p = hil("test", "acceptance", "--out", str(out), "--dask", "local:1", timeout=900)
    assert p.returncode == 0, f"{p.stdout[-4000:]}\n{p.stderr[-2000:]}"
    doc = json.loads((out / "verdicts.json").read_text())
    # skipped in SIL: ACC-7 to ACC-14, the bus's (ACC-7 to ACC-11 run in real time below, ACC-12's
    # lockstep DTC check is test_the_same_checks_run_in_lockstep_and_skip_what_cannot's B-1, ACC-13
    # and ACC-14 run in lockstep below)
    assert doc["counts"] == {"pass": 8, "fail": 0, "error": 0, "skipped": 8} and doc["source"] == "builtin:acceptance", doc["counts"]


@pytest.mark.realtime
@pytest.mark.bus
@pytest.mark.slow
def test_the_rigs_claims_in_real_time_time_the_fault_cases_safe_states_on_the_bus(tmp_path):
    """``hil test acceptance --mode realtime --only ...``: ACC-7 on the wall clock, the fault
    cases' safe states, each reaction timed from the frames of its run's bus.log, and ACC-11, the
    brake ECU's commands-lost DTC read over UDS at the run's end. About 110 s: ACC-7 is mpc's
    whole stop in real time (36 s), each fault case 12-14 s, ACC-11 5 s, each with its fixed cost."""
    out = tmp_path / "out"
    p = hil("test", "acceptance", "--mode", "realtime", "--only", "ACC-7,ACC-8,ACC-9,ACC-10,ACC-11", "--out", str(out), timeout=900)
    doc = json.loads((out / "verdicts.json").read_text())
    said = "\n".join(f"{v['requirement']} {v['verdict']}: {v['why']} {[(j['predicate'], j['measured']) for j in v['judged']]}"
                     for v in doc["verdicts"] if v["verdict"] != "skipped")  # fmt: skip
    assert p.returncode == 0 and doc["counts"] == {"pass": 5, "fail": 0, "error": 0, "skipped": 0}, f"{said}\n{p.stderr[-2000:]}"
    by = {v["requirement"]: v for v in doc["verdicts"]}
    for rid, limit_ms in (("ACC-8", 80.0), ("ACC-9", 160.0), ("ACC-10", 160.0)):
        (timed,) = [j for j in by[rid]["judged"] if " within " in j["predicate"]]
        # a reaction takes at least the 50 ms time-out: less would mean the trigger was misread
        assert timed["unit"] == "ms" and 50.0 <= timed["measured"] <= limit_ms, (rid, timed)
        rows = json.loads((tmp_path / "out" / "checks" / f"{rid}-1" / "faults.json").read_text())
        # what a fault check's expect may name when its spec is read (hil.artefacts.names)
        from hil.artefacts.names import FAULT_ROW_KEYS

        assert not {k for r in rows for k in r} - set(FAULT_ROW_KEYS), (rid, sorted({k for r in rows for k in r}))
    # ACC-11: C1012 confirmed its time-out (50 ms) and debounce (100 ms) after the last command, at most a
    # period or two more (the ECU's tick, the recorder's stamp); no other DTC; none left after the clear
    judged = {j["predicate"]: j for j in by["ACC-11"]["judged"]}
    timed = judged["dtc C1012 confirmed within 300 ms of BRAKE_TORQUE_CMD stopping"]
    assert timed["unit"] == "ms" and 140.0 <= timed["measured"] <= 300.0, timed
    assert judged["no dtc confirmed but C1012"]["measured"] == 0 and judged["dtc cleared stays cleared"]["measured"] == 0, judged
    read = json.loads((out / "checks" / "ACC-11-1" / "run" / "dtcs.json").read_text())
    # every DTC with anything to say (C1016 is listed untested, 0x50: the run has no restbus)
    (lost,) = [d for d in read["dtcs"] if d["status"] & 0x2F]
    assert lost["code"] == "C1012" and lost["snapshot"]["t_s"] > 3.0, read


@pytest.mark.bus
@pytest.mark.slow
def test_a_failed_brake_and_a_lost_weight_on_wheels_are_each_their_dtc_in_lockstep(tmp_path):
    """``hil test acceptance --mode lockstep --only ACC-13,ACC-14``: the fault cases
    brake-left-hydraulic-3s and restbus-wow-lost-3s, two 5 s lockstep runs with the ECU's DTCs
    read at their end (about 17 s)."""
    out = tmp_path / "out"
    p = hil("test", "acceptance", "--mode", "lockstep", "--only", "ACC-13,ACC-14", "--out", str(out), timeout=600)
    doc = json.loads((out / "verdicts.json").read_text())
    by = {v["requirement"]: v for v in doc["verdicts"]}
    assert p.returncode == 0 and by["ACC-13"]["verdict"] == by["ACC-14"]["verdict"] == "pass", (by, p.stdout[-2000:], p.stderr[-2000:])
    # ACC-14: weight on the left main gear lost on the supplier map's restbus at 3 s; the ECU sees it in the
    # period of 3.00 or 3.01 s (LGCIU_WOW goes every other period), C1016's 100 ms later
    (rest,) = json.loads((out / "checks" / "ACC-14-1" / "faults.json").read_text())
    assert rest["dtcs"] == ["C1016"] and 0.1 <= rest["reaction_s"] <= 0.12 and rest["recorder_frames_lost"] == 0, rest
    (row,) = json.loads((out / "checks" / "ACC-13-1" / "faults.json").read_text())
    # at the step of 40 kN m or so that the left brake holds at 3 s: 10 % of 90 kN m short at 300 kN m/s
    # is 30 ms, confirmed 20 ms later; the ECU's snapshot is stamped in whole milliseconds
    assert row["dtcs"] == ["C1014"] and 0.03 <= row["reaction_s"] <= 0.1, row
    series = (out / "checks" / "ACC-13-1" / "brake-left-hydraulic-3s" / "timeseries.csv").read_text().splitlines()
    cols = series[0].split(",")
    t, left, right = cols.index("t_s"), cols.index("brake_left_Nm"), cols.index("brake_right_Nm")
    rows = [[float(x) for x in line.split(",")] for line in series[1:]]
    before = [r for r in rows if 2.5 <= r[t] < 3.0]
    after = [r for r in rows if r[t] >= 3.5]
    assert min(r[left] for r in before) > 20e3 and max(r[left] for r in after) < 1e3, "the left brake held, then lost everything"
    assert max(r[right] for r in after) > 0.0, "the right brake goes on braking"


@pytest.mark.bus
@pytest.mark.slow
def test_the_same_checks_run_in_lockstep_and_skip_what_cannot(tmp_path):
    short = short_scenario(tmp_path, 6.0)
    spec = tmp_path / "bus.toml"
    spec.write_text(f'''name = "bus"
controller = "lqr"
[[requirement]]
id = "B-1"
text = "within 1 m for the first 6 s"
  [[requirement.check]]
  scenario = "{short.name}"
  expect = ["max_abs_lateral_m <= 1.0", "left_runway == false"]
  over = ["abs(rudder_cmd_deg) <= 20.0 for t_s >= 1"]
  bus = ["all"]
  dtc = ["no dtc confirmed"]
  brakes = "ecu"
[[requirement]]
id = "B-2"
text = "SIL only"
  [[requirement.check]]
  scenario = "paper-0.9-0.3"
  modes = ["sil"]
  expect = ["left_runway == false"]
''')
    out = tmp_path / "out"
    p = hil("test", str(spec), "--mode", "lockstep", "--out", str(out), "--junit", str(tmp_path / "j.xml"), timeout=900)
    assert p.returncode == 0, f"{p.stdout[-3000:]}\n{p.stderr[-2000:]}"
    doc = json.loads((out / "verdicts.json").read_text())
    assert doc["counts"] == {"pass": 1, "fail": 0, "error": 0, "skipped": 1}, doc
    run = json.loads((out / "checks" / "B-1-1" / "run" / "metrics.json").read_text())
    assert run["mode"] == "lockstep" and run["status"] == "completed" and run["brakes"] == "ecu", run
    judged = {j["predicate"]: j for j in doc["verdicts"][0]["judged"]}
    assert judged["BRAKE_STATUS sound on the bus"]["passed"] and judged["WHEEL_SPEEDS sound on the bus"]["passed"], judged
    # the emulated ECU's DTCs, read over UDS at the run's end (hil run --diag read): a clean lockstep run sets none
    assert judged["no dtc confirmed"]["passed"] and judged["no dtc confirmed"]["measured"] == 0, judged["no dtc confirmed"]
    read = json.loads((out / "checks" / "B-1-1" / "run" / "dtcs.json").read_text())
    # every DTC tested and passed but C1016, the aircraft data's, which a run without a restbus
    # never tests (its testNotCompleted bits, 0x50, as ISO 14229-1 has an untested DTC)
    assert read["error"] is None and [(d["code"], d["status"]) for d in read["dtcs"]] == [("C1016", 0x50)], read


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("chromium") is None, reason="chromium is not installed (./rig test installs it)")
def test_the_report_opens_in_a_headless_browser(example_spec, tmp_path):
    """report.html as a reviewer sees it: chromium renders it to a PNG whose rows are green (pass)
    and red (the failing REQ-11), with the plots below."""
    out = example_spec[0]
    png = tmp_path / "report.png"
    p = subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--window-size=1400,1100",
                        f"--screenshot={png}", (out / "report.html").as_uri()], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert p.returncode == 0 and png.exists(), p.stderr[-2000:]
    import matplotlib.image

    img = (matplotlib.image.imread(png)[..., :3] * 255).round().astype(int)
    assert img.shape[:2] == (1100, 1400), img.shape
    colours = {tuple(c) for c in img.reshape(-1, 3)[:: 7]}
    green, red = (0xD8, 0xF5, 0xD8), (0xF8, 0xD0, 0xD0)  # the report's pass and fail rows
    assert green in colours and red in colours, "no pass (green) or fail (red) row in the picture"


PYTEST_CHECKS = '''
def test_holds(rig):
    r = rig.sil("paper-0.9-0.3", "lqr", **{"sim.max_time_s": 6.0})
    r.require("left_runway == false", "abs(y_m) <= 1.0 for t_s >= 1")


def test_fails_with_its_numbers(rig):
    r = rig.sil("paper-0.9-0.3", "none")
    r.require("max_abs_lateral_m <= 3.0")
'''


@pytest.mark.slow
def test_the_pytest_plugins_rig_fixture_reports_numbers_into_junit(tmp_path):
    """The entry point registers the fixture in any pytest of this environment; a failure says
    the measured value and the limit; --junitxml carries the headline metrics as properties."""
    (tmp_path / "test_mine.py").write_text(PYTEST_CHECKS)
    junit = tmp_path / "j.xml"
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--junitxml={junit}", "test_mine.py"],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)  # fmt: skip
    assert p.returncode == 1, p.stdout[-3000:]
    xml = JUnitXml.fromfile(str(junit))
    assert (xml.tests, xml.failures) == (2, 1), (xml.tests, xml.failures)
    cases = {c.name: c for suite in xml for c in suite}
    message = next(r for r in cases["test_fails_with_its_numbers"].result if isinstance(r, Failure)).message
    assert "max_abs_lateral_m = " in message and " m, limit <= 3 m" in message, message
    props = {q.name: q.value for q in cases["test_holds"].child(Properties)}
    assert props.get("rig-1.left_runway") == "False" and "rig-1.max_abs_lateral_m" in props, props
