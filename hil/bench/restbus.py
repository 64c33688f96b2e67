"""``hil bench --restbus``: the restbus node's send timing (docs/bench.md, the restbus).

Each repeat is one ``hil run --mode realtime`` on a signal map with a ``[restbus]`` (the example
supplier map by default); from its bus.log, per restbus message, the periods between its frames
from the plant's first period on, as p50, p99 and max in ms, and how many frames. The table is
the median of the repeats' figures; ``--docs FILE`` writes it between the file's
``restbus-timing`` markers, so docs/bench.md holds what the last such command measured.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np

from hil.errors import HilError

BEGIN, END = "<!-- restbus-timing:begin", "<!-- restbus-timing:end -->"
FIGURES = ("p50_ms", "p99_ms", "max_ms")


def restbus_once(scenario: str, duration_s: float, out: Path, signal_map: Path, bus: str | None = None) -> dict:
    """One real-time run; per restbus message its cycle, frames and period percentiles."""
    from hil.acceptance.judge import run_frames
    from hil.bus.codec import frame_key, load_codec

    cmd = [sys.executable, "-m", "hil.cli", "run", "--scenario", scenario, "--controller", "lqr", "--mode", "realtime",
           "--signal-map", str(signal_map), "--duration", f"{duration_s:g}", "--no-plot", "--out", str(out),
           *(["--bus", bus] if bus else [])]  # fmt: skip
    p = subprocess.run(cmd, check=False, capture_output=True, text=True)
    if p.returncode != 0:
        raise HilError(f"bench: hil run failed ({p.returncode}): {(p.stderr.strip().splitlines() or [''])[-1]}")
    codec = load_codec(None, signal_map)
    frames = run_frames(out / "bus.log", codec)
    per = {}
    for name in (n for n in codec.restbus_names() if not codec.is_event(n)):  # an on-change message has no period
        fid = codec.frame_id(name)
        ts = np.array([f.timestamp for f in frames if frame_key(f) == fid])
        periods = np.diff(ts) * 1e3
        figures = {k: float(np.percentile(periods, q)) for k, q in zip(FIGURES, (50, 99, 100), strict=True)} if periods.size else {}
        per[name] = {"cycle_ms": codec.cycle_time_s(name) * 1e3, "frames": int(ts.size), **figures}
    return {"bus": json.loads((out / "timing.json").read_text()).get("bus"), "messages": per}


def cyclic_once(duration_s: float, signal_map: Path, bus: str) -> dict:
    """The baseline (``hil.bench.restbus_cyclic``): python-can's cyclic tasks, in a private network
    namespace of their own where the bus is udp_multicast (as hil run's is)."""
    from hil.bus.netns import run_in_private_netns

    argv = [sys.executable, "-m", "hil.bench.restbus_cyclic", str(signal_map), f"{duration_s:g}", bus]
    p = (run_in_private_netns(argv, capture_output=True, text=True, timeout=duration_s + 120) if bus.startswith("udp_multicast")
         else subprocess.run(argv, capture_output=True, text=True, timeout=duration_s + 120))  # fmt: skip
    if p.returncode != 0:
        raise HilError(f"bench: python-can's cyclic tasks failed ({p.returncode}): {(p.stderr.strip().splitlines() or [''])[-1]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def median(runs: list[dict]) -> dict:
    out = {}
    for name in runs[0]["messages"]:
        rows = [r["messages"][name] for r in runs]
        out[name] = {"cycle_ms": rows[0]["cycle_ms"], "frames": statistics.median(r["frames"] for r in rows),
                     **{k: statistics.median(r[k] for r in rows if k in r) for k in FIGURES if all(k in r for r in rows)}}  # fmt: skip
    return out


def table(report: dict) -> str:
    """The node's figures and the baseline's, message by message; the ratio of their p99 deviations
    from the cycle (how far the worst 1 % of periods stray), measured in the same invocation."""
    lines = [f"Median of {report['repeat']} real-time runs of {report['duration_s']:g} s simulated, {report['bus']}, "
             f"{report['signal_map']}, each followed by python-can's cyclic tasks on the same messages for as long "
             f"(`{report['command']}`, {report['date']}):", "",
             "| message | cycle | sender | frames | period p50 | period p99 | period max | p99 off the cycle, node / python-can |",
             "|---|---:|---|---:|---:|---:|---:|---:|"]  # fmt: skip
    nan = float("nan")
    for name, m in report["median"].items():
        c = report["median_cyclic"].get(name, {})
        off = abs(m.get("p99_ms", nan) - m["cycle_ms"]), abs(c.get("p99_ms", nan) - m["cycle_ms"])
        for who, f, ratio in (("restbus node", m, f"{off[0] / off[1]:.2f}" if off[1] else "-"), ("python-can task", c, "")):
            lines.append(f"| `{name}` | {m['cycle_ms']:g} ms | {who} | {f.get('frames', 0):.0f} | {f.get('p50_ms', nan):.2f} ms | "
                         f"{f.get('p99_ms', nan):.2f} ms | {f.get('max_ms', nan):.2f} ms | {ratio} |")  # fmt: skip
    return "\n".join(lines)


def write_docs(path: Path, text: str, command: str) -> None:
    doc = Path(path).read_text()
    if BEGIN not in doc or END not in doc:
        raise HilError(f"{path}: no {BEGIN} ... {END} block to write the table into")
    head, rest = doc.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    Path(path).write_text(f"{head}{BEGIN} ({command}) -->\n{text}\n{END}{tail}")
