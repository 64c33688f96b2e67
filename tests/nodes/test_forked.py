"""When hil run may fork its nodes (hil.nodes.forked.can_fork), each case in a fresh interpreter
as a launcher is one; and a forked child made what a new process would be."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests.conftest import REPO

CASES = {
    "plain": ("", {}, True),
    "asked for exec": ("", {"HIL_NODE_START": "exec"}, False),
    "a second thread": ("import threading; threading.Thread(target=threading.Event().wait, daemon=True).start()", {}, False),
    "rerun loaded": ("import rerun", {}, True),  # it crosses a fork: hil run loads it for its nodes
    "a rerun stream open": ("from hil.recording.stream import Recording; Recording(None, 'x')", {}, False),
    "pyarrow loaded": ("import pyarrow", {}, True),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_launcher_forks_only_from_one_thread_without_a_rerun_stream(case):
    prelude, env, want = CASES[case]
    code = f"{prelude}\nfrom hil.nodes.forked import can_fork; print(can_fork())"
    env = {k: v for k, v in os.environ.items() if k != "HIL_NODE_START"} | env
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, env=env, timeout=120)
    assert p.returncode == 0 and p.stdout.strip() == str(want), (case, p.stdout, p.stderr[-800:])


CHILD_REPORT = r"""
import json, os, signal, sys
print(json.dumps({"sid": os.getsid(0) == os.getpid(), "fds": sorted(int(f) for f in os.listdir("/proc/self/fd")),
                  "env": os.environ.get("PROBE"), "sigterm": signal.getsignal(signal.SIGTERM) == signal.SIG_DFL,
                  "comm": open("/proc/self/comm").read().strip(), "argv": sys.argv[1:]}), flush=True)
"""


def test_a_forked_child_has_its_own_session_descriptors_environment_and_signals(tmp_path):
    """A parent holding a stray descriptor and a SIGTERM handler forks a child through
    ForkedNode that runs a report in place of a node's command; the report (its stdout) and
    its stderr both come back in its log (hil run's channel is a pipe of its own, among the
    descriptors it is given), its exit status through ``wait``."""
    script = tmp_path / "parent.py"
    script.write_text(f"""
import os, signal, sys
sys.path.insert(0, {str(REPO)!r})
from hil import cli
from hil.nodes.forked import ForkedNode
from hil.nodes.lifetime import die_with_parent
signal.signal(signal.SIGTERM, lambda *a: None)
stray = os.open(os.devnull, os.O_RDONLY)  # a descriptor the child must not keep
keep = os.open(os.devnull, os.O_RDONLY)
os.set_inheritable(keep, True)
def report(argv):
    exec({CHILD_REPORT!r})
    print("to the log", file=sys.stderr)
    return 7
cli.main = report
cli.end_process = lambda code: sys.exit(code)
log = open({str(tmp_path / 'child.log')!r}, "w")
child = ForkedNode(["plant", "--out", "x"], log=log, pass_fds=(keep,), env={{"PROBE": "yes"}}, before_exec=die_with_parent)
print("keep", keep, "exit", child.wait(30))
""")
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    (tail,) = p.stdout.strip().splitlines()
    report_line, said = (tmp_path / "child.log").read_text().strip().splitlines()
    got = json.loads(report_line)
    keep = int(tail.split()[1])
    assert got["sid"] and got["sigterm"] and got["env"] == "yes" and got["argv"] == ["plant", "--out", "x"], got
    assert got["fds"][:3] == [0, 1, 2] and keep in got["fds"] and len(got["fds"]) <= 5, got["fds"]  # 0-2, keep, listdir's own
    assert tail.endswith("exit 7"), tail
    assert said == "to the log", said
