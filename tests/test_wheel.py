"""The rig as a wheel: built from the checkout's files, installed into a fresh venv that sees
nothing of the checkout, and run from an empty folder. The DBCs, the example signal map, the
scenarios and the campaigns must come from the installed package (``importlib.resources``), not
from the source tree's layout, which a wheel does not have.

The fresh venv gets the project's dependencies from this test's venv through a ``.pth`` file
holding one plain path: that adds the directory to ``sys.path`` but does not run the ``.pth``
files in it, so the editable install's finder (which maps ``hil`` to the checkout) stays out.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from hil.config.scenario import load_scenario

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
OPENED = "test_wheel: opened "
# In the fresh venv only: every process reports each .dbc it opens, so the test sees which DBC a
# real `hil` command read. A .pth line starting with "import" runs at start-up.
AUDIT_PTH = ("import sys; sys.addaudithook(lambda event, args: event == 'open' and str(args[0]).endswith('.dbc')"
             f" and print({OPENED!r} + str(args[0]), file=sys.stderr))\n")  # fmt: skip


def shown(p: subprocess.CompletedProcess) -> str:
    return f"{p.args}\nexit {p.returncode}\n--- stdout\n{p.stdout[-4000:]}\n--- stderr\n{p.stderr[-4000:]}"


def printed_json(p: subprocess.CompletedProcess):
    assert p.returncode == 0, shown(p)
    try:
        return json.loads(p.stdout)
    except json.JSONDecodeError:
        raise AssertionError(f"not JSON on stdout\n{shown(p)}") from None


def run(cmd: list, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=600, **kw)


def copy_checkout(dest: Path) -> None:
    """The files git tracks or would track (new files not yet added count; ignored ones such as
    .venv and build/ do not), so the wheel is built from the tree as it is, and its build/ and
    egg-info land in the copy rather than in the checkout."""
    p = run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=REPO)
    assert p.returncode == 0, shown(p)
    for name in filter(None, p.stdout.split("\0")):
        if (REPO / name).is_file():  # a tracked file deleted in the work tree is listed too
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, dest / name)


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    """(the fresh venv's bin folder, its site-packages, the environment to run its commands in)."""
    tmp = tmp_path_factory.mktemp("wheel")
    (tmp / "src").mkdir()
    copy_checkout(tmp / "src")
    # --no-index: nothing to fetch, and a path pip mistook for a name must not reach a registry
    p = run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
             "-w", tmp / "dist", tmp / "src"])  # fmt: skip
    assert p.returncode == 0, shown(p)
    wheels = list((tmp / "dist").glob("aog_hil_rig-*.whl"))
    assert len(wheels) == 1, f"expected one wheel in {tmp / 'dist'}, got {wheels}\n{shown(p)}"

    venv = tmp / "venv"
    p = run([sys.executable, "-m", "venv", "--without-pip", venv])  # this venv's pip installs into it
    assert p.returncode == 0, shown(p)
    python = venv / "bin" / "python"
    p = run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index", wheels[0]])
    assert p.returncode == 0, shown(p)
    p = run([python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"])
    site = Path(p.stdout.strip())
    assert p.returncode == 0 and site.is_relative_to(venv) and (site / "hil").is_dir(), shown(p)
    deps = {sysconfig.get_path("purelib"), sysconfig.get_path("platlib")}
    (site / "_test_wheel_deps.pth").write_text("".join(f"{d}\n" for d in sorted(deps)))
    (site / "_test_wheel_audit.pth").write_text(AUDIT_PTH)

    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    # Empty: the first run compiles every kernel it needs from nothing. The inherited cache would
    # not be reused anyway (numba keys its entries on each source file's path).
    env["NUMBA_CACHE_DIR"] = str(tmp / "numba-cache")
    return venv / "bin", site, env


def empty_folder(tmp_path: Path) -> Path:
    work = tmp_path / "empty"
    work.mkdir()
    assert REPO not in work.resolve().parents, f"{work} must be outside the checkout {REPO}"
    return work


def opened_dbcs(stderr: str) -> set[str]:
    return {line[len(OPENED):] for line in stderr.splitlines() if line.startswith(OPENED)}


def test_the_fresh_venv_imports_the_wheel_not_the_checkout(fresh, tmp_path):
    bindir, site, env = fresh
    code = ("import json, sys, hil, dbc, plant, controllers\n"
            "print(json.dumps({'files': [m.__file__ for m in (hil, dbc, plant, controllers)], 'path': sys.path,"
            " 'finders': [repr(f) for f in sys.meta_path]}))")  # fmt: skip
    p = run([bindir / "python", "-c", code], cwd=empty_folder(tmp_path), env=env)
    seen = printed_json(p)
    for file in seen["files"]:
        assert Path(file).is_relative_to(site), f"{file} is not in the fresh venv's {site}\n{shown(p)}"
    # (this test's .venv, inside the checkout, is on it for the dependencies; the checkout itself must not be)
    assert REPO not in [Path(d).resolve() for d in seen["path"] if d], f"the checkout is on sys.path\n{shown(p)}"
    assert not any("editable" in f.lower() for f in seen["finders"]), f"an editable finder is active\n{shown(p)}"


def test_sil_runs_from_an_empty_folder_on_the_packaged_dbc(fresh, tmp_path):
    bindir, site, env = fresh
    work = empty_folder(tmp_path)
    p = run([bindir / "hil", "sil", "--scenario", "paper-0.9-0.3", "--controller", "lqr", "--out", "r"], cwd=work, env=env)
    assert p.returncode == 0, shown(p)
    assert opened_dbcs(p.stderr) == {str(site / "dbc" / "aog.dbc")}, shown(p)
    metrics_file = work / "r" / "metrics.json"
    assert metrics_file.is_file(), f"no {metrics_file}\n{shown(p)}"
    m = json.loads(metrics_file.read_text())
    runway = load_scenario("paper-0.9-0.3").plant.runway
    summary = {k: m.get(k) for k in ("status", "end_reason", "left_runway", "stop_distance_m", "max_abs_lateral_m")}
    assert m["status"] == "completed" and m["end_reason"] == "stopped" and m["left_runway"] is False, summary
    assert math.isfinite(m["stop_distance_m"]) and 0 < m["stop_distance_m"] < runway.length_m, summary
    assert math.isfinite(m["max_abs_lateral_m"]) and m["max_abs_lateral_m"] < runway.width_m / 2, summary


def test_builtins_and_the_example_map_load_through_the_package(fresh, tmp_path):
    bindir, site, env = fresh
    code = ("import json\n"
            "from hil.config.scenario import builtin_names, load_scenario\n"
            "from hil.config.campaign import builtin_campaigns, load_campaign\n"
            "from hil.bus.codec import load_codec\n"
            "from hil.bus.dbc import DEFAULT_DBC, shipped\n"
            "from plant.jit import code_fingerprint\n"
            "print(json.dumps({'scenarios': {n: load_scenario(n).name for n in builtin_names()},\n"
            "    'campaigns': {n: len(load_campaign(n).cases) for n in builtin_campaigns()},\n"
            "    'default_dbc': str(DEFAULT_DBC), 'example_map': str(shipped('examples/supplier_ecu.toml')),\n"
            "    'mapped': load_codec(None, shipped('examples/supplier_ecu.toml')).signal_map is not None,\n"
            "    'fingerprint': code_fingerprint()}))")  # fmt: skip
    p = run([bindir / "python", "-c", code], cwd=empty_folder(tmp_path), env=env)
    got = printed_json(p)
    assert set(got["scenarios"]) == {f.stem for f in (REPO / "hil" / "config" / "scenarios").glob("*.toml")}, shown(p)
    assert set(got["campaigns"]) == {f.stem for f in (REPO / "hil" / "config" / "campaigns").glob("*.toml")}, shown(p)
    assert all(n > 0 for n in got["campaigns"].values()), shown(p)
    assert got["default_dbc"] == str(site / "dbc" / "aog.dbc"), shown(p)
    assert got["example_map"] == str(site / "dbc" / "examples" / "supplier_ecu.toml") and got["mapped"], shown(p)
    # plant/jit.py hashes plant/ and controllers/ beside it; none found would hash nothing
    assert got["fingerprint"] != hashlib.sha1().hexdigest()[:16], shown(p)


def test_busload_and_check_help_run_from_the_wheel(fresh, tmp_path):
    bindir, site, env = fresh
    work = empty_folder(tmp_path)
    p = run([bindir / "hil", "busload"], cwd=work, env=env)
    assert p.returncode == 0 and p.stdout.startswith(f"{site / 'dbc' / 'aog.dbc'}:"), shown(p)
    assert "BRAKE_TORQUE_CMD" in p.stdout and opened_dbcs(p.stderr) == {str(site / "dbc" / "aog.dbc")}, shown(p)
    p = run([bindir / "hil", "check", "--help"], cwd=work, env=env)
    assert p.returncode == 0 and "shipped with the package" in " ".join(p.stdout.split()), shown(p)


def test_a_plugin_package_installs_beside_the_wheel_and_runs_by_its_name(fresh, tmp_path):
    """examples/controller-template as a user installs it: its entry point names it template-pd
    for every command; the same law by its file's path gives the same metrics, to the bit."""
    bindir, site, env = fresh
    template = tmp_path / "template"
    shutil.copytree(REPO / "examples" / "controller-template", template)
    p = run([sys.executable, "-m", "pip", "--python", bindir / "python", "install", "--no-deps", "--no-build-isolation",
             "--no-index", template])  # fmt: skip
    assert p.returncode == 0, shown(p)
    work = empty_folder(tmp_path)
    p = run([bindir / "hil", "sil", "--scenario", "paper-0.9-0.3", "--controller", "template-pd", "--out", "named"], cwd=work, env=env)
    assert p.returncode == 0, shown(p)
    law = template / "src" / "template_pd" / "law.py"
    p = run([bindir / "hil", "sil", "--scenario", "paper-0.9-0.3", "--controller", f"{law}:PdLaw", "--out", "by-path"],
            cwd=work, env=env)  # fmt: skip
    assert p.returncode == 0, shown(p)
    named, by_path = (json.loads((work / d / "metrics.json").read_text()) for d in ("named", "by-path"))
    timing = {"run_id", "wall_time_s", "realtime_factor", "solve_time_p50_us", "solve_time_p99_us", "solve_time_max_us"}
    differ = {k: (named[k], by_path.get(k)) for k in named if k not in timing and named[k] != by_path.get(k)}
    assert named["controller"] == "template-pd" and named["status"] == "completed" and not differ, differ
    p = run([bindir / "hil", "compare", "--controllers", "lqr,template-pd", "--dask", "local:1", "--out", "cmp"], cwd=work, env=env)
    assert p.returncode == 0, shown(p)
    table = (work / "cmp" / "compare.md").read_text()
    assert "| template-pd |" in table and "| lqr |" in table, table
