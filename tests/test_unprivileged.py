"""The rig as an ordinary user: ``hil run`` and ``hil test`` on udp_multicast, where ``unshare -n``
is refused, make their network namespace with ``unshare -rn`` (a user namespace of their own)
and run as they do as root.

Run as an ordinary user, the test runs the commands as that user. Run as root (as CI does), it
runs them as uid 1000 without a single capability, in a user namespace that maps it to the
files' owner (``unshare --user --map-user=1000``): an ordinary user who owns the checkout and
its Python, as an engineer owns a clone of their own (on this machine Python itself lives under
``/root``, which no other uid of the host may enter).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests.conftest import short_scenario

pytestmark = [pytest.mark.bus, pytest.mark.slow]
USER = 1000


def _as_user(argv: list[str]) -> list[str]:
    if os.geteuid() != 0:
        return argv
    return ["unshare", "--user", f"--map-user={USER}", f"--map-group={USER}", "--", *argv]


def _run(home, *argv: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "HOME": str(home), "MPLCONFIGDIR": str(home / "mpl")}
    env.pop("HIL_NETNS", None)
    return subprocess.run(_as_user([*argv]), capture_output=True, text=True, timeout=timeout, env=env, cwd=home)


def test_hil_run_and_hil_test_run_as_an_ordinary_user(tmp_path):
    """Over 15 s: a lockstep ``hil run`` (six processes) and a ``hil test`` of one lockstep check,
    each in a user namespace of its own; what an engineer's first hour is made of."""
    who = _run(tmp_path, "sh", "-c", "id -u; grep CapEff /proc/self/status; unshare -n true")
    said = f"exit {who.returncode}\n{who.stdout}{who.stderr}"
    assert who.stdout.split()[0] != "0" and "CapEff:\t0000000000000000" in who.stdout, said
    assert who.returncode != 0 and "Operation not permitted" in who.stderr, f"unshare -n works for this user: {said}"
    hil = [sys.executable, "-m", "hil.cli"]
    scenario = short_scenario(tmp_path, 2.0)
    spec = tmp_path / "spec.toml"
    spec.write_text(f'name = "as a user"\ncontroller = "lqr"\n[[requirement]]\nid = "U-1"\ntext = "stays on"\n'
                    f'  [[requirement.check]]\n  scenario = "{scenario.name}"\n  modes = ["lockstep"]\n'
                    f'  expect = ["left_runway == false"]\n')  # fmt: skip
    run = _run(tmp_path, *hil, "run", "--scenario", str(scenario), "--controller", "lqr", "--mode", "lockstep", "--no-plot",
               "--out", str(tmp_path / "run"))  # fmt: skip
    said = f"exit {run.returncode}\n{run.stdout[-2000:]}\n{run.stderr[-2000:]}"
    assert run.returncode == 0, said
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["status"] == "completed" and m["end_reason"] == "max_time" and not m["left_runway"], (m, said)
    test = _run(tmp_path, *hil, "test", str(spec), "--mode", "lockstep", "--out", str(tmp_path / "test"))
    said = f"exit {test.returncode}\n{test.stdout[-2000:]}\n{test.stderr[-2000:]}"
    assert test.returncode == 0, said
    doc = json.loads((tmp_path / "test" / "verdicts.json").read_text())
    assert doc["counts"] == {"pass": 1, "fail": 0, "error": 0, "skipped": 0}, (doc["counts"], said)
