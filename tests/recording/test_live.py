"""The live view (hil run --live): every node's data reaches a rerun viewer while a real-time
run goes on, through the proxy the run hosts (and, on udp_multicast, the port forwarded into the
run's network namespace); a viewer that goes, or the proxy itself going, costs the run nothing.
The viewers here are rerun's own (``rerun --connect URL --save FILE``), read back as files."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from hil.errors import ConfigError
from hil.recording.live import Endpoint, free_port, log_of, node_url, parse_endpoint, saving_viewer
from hil.recording.read import entity_rows, verify
from tests.conftest import REPO, hil, hil_start

pytestmark = [pytest.mark.filterwarnings("ignore:RRD file has no footer"),  # a viewer's file, saved as it streamed
              pytest.mark.xdist_group("live-viewers")]  # one worker: a test here holds rerun's default port 9876


def wait_for_line(proc: subprocess.Popen, text: str, timeout_s: float = 120.0) -> list[str]:
    lines = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line)
        if text in line:
            return lines
    raise AssertionError(f"no {text!r} from hil run within {timeout_s} s: {''.join(lines)[-2000:]}")


def said_by(viewer: Path) -> str:
    try:
        text = re.sub(r"\x1b\[[0-9;]*m", "", log_of(viewer).read_text(errors="replace"))  # rerun's log colours
        return " | ".join(text.strip().splitlines()[-6:])[-1500:]
    except OSError:
        return "no log"


def rows(path: Path) -> dict[str, int]:
    try:
        return entity_rows(path)
    except Exception:  # noqa: BLE001 - a file that has only its first bytes yet
        return {}


@pytest.mark.parametrize("text, want", [
    ("", Endpoint("127.0.0.1", 9877)), ("9000", Endpoint("127.0.0.1", 9000)),
    ("0.0.0.0:9000", Endpoint("0.0.0.0", 9000)), ("[::1]:9000", Endpoint("::1", 9000)),
])  # fmt: skip
def test_an_endpoint_is_loopback_unless_told_otherwise(text, want):
    assert parse_endpoint(text) == want
    assert want.url.startswith("rerun+http://127.0.0.1:" if want.host in ("127.0.0.1", "0.0.0.0") else "rerun+http://[::1]:")


@pytest.mark.parametrize("text", ["abc", "70000", ":9000", "host:"])
def test_a_bad_endpoint_is_one_error_naming_it(text):
    with pytest.raises(ConfigError, match=r"^--live: endpoint: expected \[HOST:\]PORT"):
        parse_endpoint(text)


def test_a_nodes_live_url_is_a_rerun_url_or_a_port():
    assert node_url("rerun+http://10.0.0.2:9876/proxy") == "rerun+http://10.0.0.2:9876/proxy"
    assert node_url("9876") == "rerun+http://127.0.0.1:9876/proxy"
    with pytest.raises(ConfigError, match=r"^--live: URL: expected rerun\+http://HOST:PORT/proxy"):
        node_url("http://127.0.0.1:9876/")


def test_a_live_port_in_use_is_refused_before_anything_runs(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        p = hil("run", "--controller", "lqr", "--duration", "1", "--live", str(port), "--out", str(tmp_path / "run"), timeout=120)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and lines[0].startswith("hil run: error: --live: endpoint:"), (p.returncode, p.stderr)
    assert "in use" in lines[0] and not (tmp_path / "run").exists(), lines[0]


def test_a_saving_viewer_stays_up_when_reruns_default_port_is_taken(tmp_path):
    # rerun's viewer also serves SDKs, on 9876 by default; bound there but not listening (what a
    # viewer started a moment earlier looks like) sent "--port auto" out at once with an empty file
    from hil.recording.live import Proxy
    from hil.recording.stream import Recording

    held = socket.socket()
    try:
        held.bind(("127.0.0.1", 9876))
    except OSError:
        held.close()
        held = None  # someone listens there already: the same race cannot be made, the rest still runs
    proxy = Proxy(Endpoint("127.0.0.1", free_port()), tmp_path / "proxy.log")
    viewer = saving_viewer(proxy.endpoint.url, tmp_path / "seen.rrd")
    try:
        rec = Recording(None, "r1", proxy.endpoint.url)
        rec.scalars("plant/state/speed_mps", [0.1 * k for k in range(50)], list(range(50)))
        rec.close()
        time.sleep(2.0)
        alive = viewer.poll() is None
    finally:
        proxy.stop(linger_s=1.0)
        try:
            viewer.wait(30)
        finally:
            if viewer.poll() is None:
                viewer.kill()
                viewer.wait()
            if held is not None:
                held.close()
    assert alive, f"the viewer ended (exit {viewer.returncode}) while the proxy was up: {said_by(tmp_path / 'seen.rrd')}"
    assert rows(tmp_path / "seen.rrd") == {"plant/state/speed_mps": 50}, said_by(tmp_path / "seen.rrd")


@pytest.mark.realtime
def test_a_live_endpoint_that_never_answers_costs_a_node_seconds_and_the_file_nothing(tmp_path):
    # what hil plant --live URL does with a viewer that is not there: its file is whole, it says so once
    script = textwrap.dedent(f"""
        import time
        from hil.recording.stream import Recording
        rec = Recording({str(tmp_path / "node.rrd")!r}, "r1", "rerun+http://127.0.0.1:{free_port()}/proxy")
        for k in range(20):
            rec.scalars("plant/state/speed_mps", [k * 0.1 + i * 0.01 for i in range(10)], list(range(10)))
            rec.flush()
        t = time.monotonic()
        rec.close()
        print(f"closed in {{time.monotonic() - t:.1f}} s")
    """)
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=REPO)
    took = time.monotonic() - t0
    assert p.returncode == 0, p.stderr[-2000:]
    said = [line for line in p.stderr.splitlines() if line.startswith("live view:")]
    assert len(said) == 1 and "lost" in said[0] and "node.rrd goes on" in said[0], p.stderr[-2000:]
    assert took < 40, f"a missing live endpoint held the process {took:.1f} s: {p.stdout}"
    assert entity_rows(tmp_path / "node.rrd") == {"plant/state/speed_mps": 200}
    assert verify(tmp_path / "node.rrd")[0]


@pytest.mark.realtime
def test_a_realtime_run_streams_every_nodes_data_to_a_viewer_as_it_goes(tmp_path):
    port, out = free_port(), tmp_path / "run"
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    run = hil_start("run", "--controller", "mpc", "--mode", "realtime", "--duration", "8", "--live", str(port), "--out", str(out))
    seen_during: dict[str, int] = {}
    watcher = leaver = None
    try:
        said = wait_for_line(run, "live view on")
        assert f"rerun --connect {url}" in said[-1], said[-1]
        watcher, leaver = saving_viewer(url, tmp_path / "live.rrd"), saving_viewer(url, tmp_path / "gone.rrd")
        deadline = time.monotonic() + 120
        while run.poll() is None and time.monotonic() < deadline:
            got = rows(tmp_path / "live.rrd")
            if all(any(k.startswith(node) and n > 0 for k, n in got.items()) for node in ("plant/", "controller/", "ecu/")):
                seen_during = got
                break
            time.sleep(0.5)
        leaver.send_signal(signal.SIGKILL)  # a viewer closed hard mid-run
        stdout, stderr = run.communicate(timeout=300)
        watcher.wait(timeout=60)  # it ends when the proxy does
    finally:
        for p in (run, watcher, leaver):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    assert run.returncode == 0, (run.returncode, stdout[-1500:], stderr[-2000:])
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "completed", metrics["status_reason"]
    live_rrd = tmp_path / "live.rrd"
    assert seen_during, (f"the viewer had no node's data while the run went on (at the end: {sorted(rows(live_rrd))[:20]}); "
                         f"the viewer said: {said_by(live_rrd)}; the run: {stderr[-1500:]}")  # fmt: skip
    assert "recording.rrd" in stdout and "verified by rerun rrd verify" in stdout, stdout[-1500:]
    # the viewer got what the recording holds: every entity, every row, the statics, the layout
    live, file = entity_rows(tmp_path / "live.rrd"), entity_rows(out / "recording.rrd")
    differ = {k: (live.get(k), n) for k, n in file.items() if live.get(k) != n}
    assert not differ, f"{len(differ)} of {len(file)} entities differ, (live, file): {dict(list(differ.items())[:10])}"
    # statics sent again with each batch (a strip's colour) stay as sent live; the merged file keeps the last
    assert set(entity_rows(tmp_path / "live.rrd", static=True)) == set(entity_rows(out / "recording.rrd", static=True))
    assert any(k.startswith("bus/") for k in live), "the bus decode did not reach the viewer at the end"


@pytest.mark.realtime
def test_the_proxy_killed_mid_run_costs_the_run_nothing(tmp_path):
    port, out = free_port(), tmp_path / "run"
    run = hil_start("run", "--controller", "lqr", "--mode", "realtime", "--duration", "6", "--live", str(port), "--out", str(out))
    try:
        wait_for_line(run, "live view on")
        proxy = _proxy_pid(port)
        time.sleep(4.0)  # into the run
        os.kill(proxy, signal.SIGKILL)
        stdout, stderr = run.communicate(timeout=300)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert run.returncode == 0, (run.returncode, stdout[-1500:], stderr[-2000:])
    assert "the live view's proxy: it ended during the run (exit -9)" in stderr, stderr[-2000:]
    assert json.loads((out / "metrics.json").read_text())["status"] == "completed"
    assert "verified by rerun rrd verify" in stdout, stdout[-1500:]
    logs = "".join(f.read_text() for f in (out / "logs").glob("*.log"))
    assert "live view: rerun+http://127.0.0.1" in logs and " lost (" in logs, "no node said its live view went"


def _proxy_pid(port: int, timeout_s: float = 120.0) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for d in Path("/proc").iterdir():
            try:
                line = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace") if d.name.isdigit() else ""
            except OSError:
                continue
            if "--serve-grpc" in line and f"--port {port} " in line:
                return int(d.name)
        time.sleep(0.1)
    raise AssertionError(f"no live-view proxy on port {port} within {timeout_s} s")
