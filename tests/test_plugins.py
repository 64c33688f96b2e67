"""Controllers from outside the rig (``hil.plugins``, ``controllers.guard``): every way to name
one, a bad one refused in one line before anything runs, and one that fails mid-run put in the
safe state with the run ended ``controller_error``, in SIL and on the bus."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from hil.config.scenario import load_scenario
from hil.errors import ConfigError
from hil.plugins import resolve
from hil.sil.loop import run_sil
from tests.conftest import REPO, hil, processes_naming, short_scenario

TEMPLATE = REPO / "examples" / "controller-template"
LAW = TEMPLATE / "src" / "template_pd" / "law.py"

BAD = '''
import math
from controllers.none import NoControl


class RaisesAt5(NoControl):
    name = "raises-at-5"

    def step(self, t_s, meas):
        if t_s >= 5.0:
            raise RuntimeError("the gain table ran out\\nat row 42")
        return super().step(t_s, meas)


class NanAt3(NoControl):
    def step(self, t_s, meas):
        cmd = super().step(t_s, meas)
        if t_s >= 3.0:
            cmd.rudder_cmd_rad = math.nan
        return cmd


class TwiceTheYawMoment(NoControl):
    name = "twice-the-yaw-moment"

    def step(self, t_s, meas):
        cmd = super().step(t_s, meas)
        cmd.yaw_moment_cmd_Nm = -2 * 655360.0  # twice CTRL_STATUS.YawMomentCmd's range
        return cmd


class PastTheStop(NoControl):
    def step(self, t_s, meas):
        cmd = super().step(t_s, meas)
        cmd.rudder_cmd_rad = 0.7 if t_s >= 2.0 else 0.0  # 40 deg: past the rudder's 20
        return cmd


class NoStep:
    def __init__(self, ctx):
        pass


class TwoArguments:
    def __init__(self, ctx, table):
        pass

    def step(self, t_s, meas):
        pass


class RaisesAtBuild(NoControl):
    def __init__(self, ctx):
        raise ValueError("no gains for an A320")


not_a_class = 3

'''


@pytest.fixture(scope="module")
def bad(tmp_path_factory):
    path = tmp_path_factory.mktemp("plugins") / "laws.py"
    path.write_text(BAD)
    return path


def test_a_file_a_module_and_a_builtin_name_each_give_the_same_law(tmp_path, monkeypatch):
    by_file = run_sil(load_scenario("paper-0.9-0.3"), f"{LAW}:PdLaw").metrics
    monkeypatch.syspath_prepend(str(TEMPLATE / "src"))
    by_module = run_sil(load_scenario("paper-0.9-0.3"), "template_pd.law:PdLaw").metrics
    differ = {k: (by_file[k], by_module[k]) for k in by_file if k not in ("wall_time_s", "realtime_factor", "solve_time_p50_us",
              "solve_time_p99_us", "solve_time_max_us") and by_file[k] != by_module[k]}  # fmt: skip
    assert not differ, differ
    assert by_file["controller"] == "template-pd" and by_file["status"] == "completed" and not by_file["left_runway"], by_file
    assert resolve("lqr").builtin and resolve("lqr").name == "lqr"


@pytest.mark.parametrize("attr, said", [
    ("NoStep", "not a controller: no step(t_s, meas) method"),
    ("TwoArguments", "its constructor cannot be called as TwoArguments(ctx)"),
    ("not_a_class", "not a class (a int)"),
    ("Missing", "no such name in"),
])  # fmt: skip
def test_a_bad_plugin_is_named_in_one_line(bad, attr, said):
    with pytest.raises(ConfigError, match="^--controller: controller: expected") as err:
        resolve(f"{bad}:{attr}")
    assert said in str(err.value) and attr in str(err.value), str(err.value)


def test_bad_plugins_exit_2_with_one_line_and_run_nothing(bad, tmp_path):
    (tmp_path / "syntax.py").write_text("def broken(:\n")
    for spec, words in ((f"{bad}:RaisesAtBuild", "ValueError: no gains for an A320"), (f"{tmp_path}/syntax.py:X", "SyntaxError"),
                        ("no_such_module_here:X", "No module named 'no_such_module_here'"), ("bogus", "module:Class"),
                        (f"{tmp_path}/absent.py:X", "no such file")):  # fmt: skip
        out = tmp_path / "out"
        p = hil("sil", "--scenario", "paper-0.9-0.3", "--controller", spec, "--out", str(out), timeout=120)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and words in lines[0] and "--controller" in lines[0], (spec, p.stderr)
        assert not out.exists(), f"{spec}: {list(out.iterdir())}"


@pytest.mark.parametrize("attr, at_s, words", [
    ("RaisesAt5", 5.0, "RuntimeError: at row 42"),
    ("NanAt3", 3.0, "rudder_cmd_rad = nan, expected a finite number"),
])  # fmt: skip
def test_a_plugin_that_fails_mid_run_leaves_the_aircraft_safe_from_the_next_period(bad, attr, at_s, words):
    r = run_sil(load_scenario("paper-0.9-0.3"), f"{bad}:{attr}")
    m, s = r.metrics, r.series
    assert m["status"] == "controller_error" and words in m["status_reason"] and f"t = {at_s:.2f} s" in m["status_reason"], m
    k = int(np.searchsorted(s["t_s"], at_s))
    assert s["t_s"][k] == pytest.approx(at_s) and (s["mode"][:k] != 2).all(), "safe before the failure"
    after = slice(k, None)  # the failing period itself already gets the safe command
    assert (s["mode"][after] == 2).all() and (s["faults"][after].astype(int) & 16).all(), set(s["mode"][after])
    assert np.abs(s["rudder_cmd_deg"][after]).max() == 0.0
    assert np.abs(s["brake_cmd_left_Nm"][after] - s["brake_cmd_right_Nm"][after]).max() < 1e-6, "symmetric braking"


def test_a_command_past_the_stop_is_sent_clamped_and_flagged_not_failed(bad):
    """A law at saturation is not a broken one: 0.7 rad asked of a rudder that stops at 20 deg
    goes out at 20 deg with COMMAND_LIMITED, each of those periods counted, and the run completes."""
    r = run_sil(load_scenario("paper-0.9-0.3"), f"{bad}:PastTheStop")
    m, s = r.metrics, r.series
    after = s["t_s"] >= 2.0 - 1e-9
    assert m["status"] == "completed" and m["controller_failed_at_s"] is None, m["status_reason"]
    assert m["commands_limited"] == {"rudder_cmd_rad": int(after.sum())}, (m["commands_limited"], int(after.sum()))
    assert np.abs(s["rudder_cmd_deg"][after] - 20.0).max() < 1e-3, s["rudder_cmd_deg"][after].min()
    flags = s["faults"].astype(int)
    assert (flags[after] & 32).all() and not (flags[~after] & 32).any() and not (flags & 16).any(), set(flags)


def test_hil_sil_exits_1_with_the_folder_complete(bad, tmp_path):
    out = tmp_path / "run"
    p = hil("sil", "--scenario", str(short_scenario(tmp_path, 8.0)), "--controller", f"{bad}:RaisesAt5", "--out", str(out),
            timeout=300, plot=True)  # fmt: skip
    assert p.returncode == 1 and "controller_error" in p.stderr and "raises-at-5" in p.stderr, p.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "controller_error" and m["controller"] == "raises-at-5", m
    assert all((out / f).exists() for f in ("timeseries.csv", "plot.png", "recording.rrd")), list(out.iterdir())


@pytest.mark.bus
@pytest.mark.slow
def test_a_plugin_that_raises_in_a_lockstep_run_ends_it_controller_error(bad, tmp_path):
    out = tmp_path / "run"
    p = hil("run", "--bus", "udp_multicast", "--mode", "lockstep", "--scenario", str(short_scenario(tmp_path, 8.0)),
            "--controller", f"{bad}:RaisesAt5", "--brakes", "ecu", "--out", str(out), timeout=600, plot=True)  # fmt: skip
    assert p.returncode == 1, f"exit {p.returncode}\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}"
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "controller_error" and "raises-at-5 at t = 5.00 s: RuntimeError: at row 42" in m["status_reason"], m
    assert m["end_reason"] == "max_time", m["end_reason"]  # the plant ran on, safe, to the scenario's end
    ts = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    after = ts["t_s"] >= 5.0 + 0.011  # the period after the failure, as the plant applies it
    assert (ts["mode"][after] == 2).all() and np.abs(ts["rudder_cmd_deg"][after]).max() == 0.0
    assert all((out / f).exists() for f in ("timing.json", "plot.png", "recording.rrd", "bus.log")), list(out.iterdir())
    assert not processes_naming(out), processes_naming(out)


def test_the_templates_own_tests_pass(tmp_path):
    env_path = f"{REPO}{':' + str(TEMPLATE / 'src')}"
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(TEMPLATE / "tests")],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path,
                       env={**__import__("os").environ, "PYTHONPATH": env_path})  # fmt: skip
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-2000:]


@pytest.mark.bus
@pytest.mark.slow
def test_a_yaw_moment_twice_the_dbcs_range_is_sent_saturated_and_counted(bad, tmp_path):
    """Issue 22's crash: ``CTRL_STATUS: YawMomentCmd: expected a value in [-655360, 655340]`` killed
    the controller node. Now the run completes, exit 0, every CTRL_STATUS of the run carries the
    range's end, and timing.json counts exactly those frames."""
    import can

    from hil.bus.codec import RigCodec

    out = tmp_path / "run"
    p = hil("run", "--bus", "udp_multicast", "--mode", "lockstep", "--scenario", str(short_scenario(tmp_path, 3.0)),
            "--controller", f"{bad}:TwiceTheYawMoment", "--brakes", "internal", "--out", str(out), timeout=600)  # fmt: skip
    assert p.returncode == 0, f"exit {p.returncode}\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}"
    assert "saturated values" in p.stdout and "CTRL_STATUS.YawMomentCmd" in p.stdout, p.stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "completed" and m["commands_limited"] == {}, m
    codec = RigCodec()
    active, at_the_end = [], 0
    with can.LogReader(str(out / "bus.log")) as reader:
        for msg in reader:
            d = codec.decode(msg)
            if d.ok and d.name == "CTRL_STATUS" and d.values["Mode"] == 1:
                active.append(d.values["YawMomentCmd"])
            elif d.ok and d.name == "CTRL_STATUS" and d.values["YawMomentCmd"] == -655360.0:
                at_the_end += 1  # FINISHED, with the last command's value
    assert active and set(active) == {-655360.0}, sorted(set(active))[:5]
    (counted,) = json.loads((out / "timing.json").read_text())["bus_health"]["ctrl"]["saturated"].items()
    # the controller counts every frame it saturated: those bus.log holds, and its FINISHED
    # CTRL_STATUS, sent as the plant ends the run, which the recorder (gone at the end-of-run
    # frame) catches or not as the two processes race (seen both ways on a loaded host)
    recorded = len(active) + at_the_end
    assert counted[0] == "CTRL_STATUS.YawMomentCmd" and recorded <= counted[1] <= len(active) + 1, (counted, len(active), at_the_end)
