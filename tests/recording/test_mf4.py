"""``bus.mf4`` (ASAM MDF 4 with the DBC embedded) read back with asammdf, as CANape or asammdf's
GUI would read it: every signal of every message equal to cantools' decode of ``bus.log``, frame
for frame, on the same clock; and a run killed with SIGKILL gets the same from ``hil export``."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import asammdf
import cantools
import numpy as np
import pytest

from hil.bus.dbc import DEFAULT_DBC
from tests.conftest import REPO, hil, hil_start, processes_naming, short_scenario

pytestmark = [pytest.mark.bus, pytest.mark.slow]


def from_log(log, db) -> dict[str, dict[str, np.ndarray]]:
    """message -> signal (and "t", the frame times) -> values, by cantools, frames up to a cut line."""
    from hil.artefacts.timing import read_log

    out: dict[str, dict[str, list]] = {}
    by_key = {(m.frame_id, m.is_extended_frame): m for m in db.messages}  # a 29-bit id is another frame
    for f in read_log(log):
        m = by_key.get((f.arbitration_id, f.is_extended_id))
        if m is None:
            continue
        d = out.setdefault(m.name, {"t": []})
        d["t"].append(f.timestamp)
        for k, v in m.decode(f.data, decode_choices=False, scaling=True).items():
            d.setdefault(k, []).append(v)
    return {m: {k: np.asarray(v, dtype=float) for k, v in d.items()} for m, d in out.items()}


def from_mf4(path, db, dbc=DEFAULT_DBC) -> dict[str, dict[str, np.ndarray]]:
    """The same, by asammdf's own bus-logging decode with the DBC, times on the file's clock."""
    mdf = asammdf.MDF(str(path))
    assert [a.file_name for a in mdf.attachments] == [dbc.name], "the DBC is not embedded"
    start = mdf.header.start_time.timestamp()
    decoded = mdf.extract_bus_logging({"CAN": [(str(dbc), 0)]})
    out = {}
    for i, group in enumerate(decoded.groups):
        names = [c.name for c in group.channels if c.name != "time"]
        (msg,) = [m for m in db.messages if {s.name for s in m.signals} == set(names)]
        d = {}
        for n in names:
            s = decoded.get(n, group=i)
            if s.samples.dtype.kind in "SU":  # a value table's text: the raw number is the value
                s = decoded.get(n, group=i, raw=True)
            d[n], d["t"] = np.asarray(s.samples, dtype=float), s.timestamps + start
        out[msg.name] = d
    return out


def assert_same(run, dbc=DEFAULT_DBC) -> None:
    db = cantools.database.load_file(str(dbc))
    want, got = from_log(run / "bus.log", db), from_mf4(run / "bus.mf4", db, dbc)
    assert sorted(got) == sorted(want), (sorted(got), sorted(want))
    for name, signals in want.items():
        for sig, values in signals.items():
            other = got[name][sig]
            assert len(other) == len(values), f"{name}.{sig}: {len(other)} samples in bus.mf4, {len(values)} frames in bus.log"
            tol = 2e-6 if sig == "t" else 1e-9  # the file's clock: float64 seconds from its start
            worst = float(np.max(np.abs(other - values))) if len(values) else 0.0
            assert worst <= tol, f"{name}.{sig}: bus.mf4 differs from bus.log by {worst:g}"


def test_a_runs_bus_mf4_decodes_to_its_bus_log_signal_for_signal(tmp_path):
    out = tmp_path / "run"
    hil("run", "--mode", "lockstep", "--controller", "lqr", "--scenario", str(short_scenario(tmp_path, 4.0)), "--out", str(out),
        ok=True, plot=True)  # fmt: skip
    assert_same(out)
    import pyarrow.parquet as pq
    table = pq.read_table(out / "timeseries.parquet")
    csv = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    assert table.column_names == list(csv.dtype.names) and table.num_rows == len(csv), (table.column_names, table.num_rows)
    assert np.allclose(table.column("y_m").to_numpy(), csv["y_m"], atol=1e-9)
    umask = os.umask(0)
    os.umask(umask)
    for name in ("bus.mf4", "timeseries.parquet", "metrics.json", "plot.png"):  # written atomically, yet as open() would
        assert (out / name).stat().st_mode & 0o777 == 0o666 & ~umask, f"{name}: mode {oct((out / name).stat().st_mode & 0o777)}"


def test_hil_record_writes_an_mf4_from_the_candump_log_beside_it(tmp_path):
    out = tmp_path / "tap.mf4"
    p = hil("record", "--bus", "virtual:quiet", "--out", str(out), "--duration", "0.3", ok=True)
    assert "0 frames written to" in p.stdout, p.stdout
    mdf = asammdf.MDF(str(out))
    assert [a.file_name for a in mdf.attachments] == ["aog.dbc"] and (tmp_path / "tap.log").exists()


def test_a_node_imports_python_can_without_asammdf_and_can_still_write_an_mf4(tmp_path):
    """The nodes, hil run and the commands that read no MF4 import python-can with asammdf hidden
    (hil.cli: its import, and pandas's, is most of a node's start-up); what they import is
    python-can without MF4, and a process that writes an MF4 after all (hil run's bus.mf4) gets
    a whole one, python-can's MF4 module loaded again."""
    log = tmp_path / "bus.log"
    log.write_text("(1.000000) vcan0 110#0102030405060708\n(1.010000) vcan0 120#0807060504030201\n")
    script = f"""
import sys
from hil.cli import _import_can_without_asammdf, _without_mf4
said = [_without_mf4(a) for a in (["plant", "--bus", "x"], ["controller"], ["brake-ecu"], ["check", "--bus", "x"],
                                   ["record", "--out", "bus.log"], ["record", "--out", "X.MF4"], ["run"], ["--debug", "sil"],
                                   ["export", "RUN", "--mf4"], ["busload", "--log", "x.mf4"])]
_import_can_without_asammdf()
import can.io.mf4
print(said, can.io.mf4.asammdf is None, "pandas" in sys.modules, "asammdf" in sys.modules)
from hil.artefacts.mf4 import write_mf4
print(write_mf4({str(log)!r}, {str(tmp_path / "bus.mf4")!r}, None))
"""
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert p.returncode == 0, p.stderr[-2000:]
    first, frames = p.stdout.strip().splitlines()
    assert first == "[True, True, True, True, True, False, True, True, False, False] True False False", first
    assert frames == "2" and len(asammdf.MDF(str(tmp_path / "bus.mf4")).get("CAN_DataFrame.ID").samples) == 2, p.stdout


@pytest.mark.realtime
def test_a_run_killed_with_sigkill_gets_its_mf4_from_hil_export(tmp_path):
    out = tmp_path / "run"
    p = hil_start("run", "--mode", "realtime", "--controller", "lqr", "--duration", "30", "--out", str(out))
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:  # a few seconds of frames, then everything at once
            if (out / "bus.log").exists() and (out / "bus.log").stat().st_size > 200_000:
                break
            time.sleep(0.2)
        for pid in processes_naming(out):
            os.kill(pid, signal.SIGKILL)
        p.wait(30)
    finally:
        if p.poll() is None:
            p.kill()
    time.sleep(1.0)
    assert not processes_naming(out), f"left running: {processes_naming(out)}"
    assert (out / "bus.log").stat().st_size > 200_000 and not (out / "bus.mf4").exists()
    e = hil("export", str(out), "--mf4", ok=True)
    assert "frames from" in e.stdout and "aog.dbc embedded" in e.stdout, e.stdout
    assert_same(out)
    bad = hil("export", str(tmp_path / "nowhere"))
    assert bad.returncode == 2 and "RUN: run: expected a run folder" in bad.stderr, bad.stderr
