"""timing.json: frame counts per message and node, period jitter, sensor-to-command latency.

Jitter and latency come from the recorder's bus log: one receiver's clock stamps every frame,
so intervals and latencies are free of clock offsets between nodes. On udp_multicast they
measure the rig's software and the host, not a CAN bus: there is no arbitration.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import can
import numpy as np

from hil.bus.codec import RigCodec, frame_key
from hil.artefacts.metrics import percentile


def _stats_ms(values_s: list[float]) -> dict:
    v = np.abs(np.asarray(values_s)) * 1e3
    return {"p50_ms": percentile(v, 50), "p99_ms": percentile(v, 99), "max_ms": float(v.max()) if v.size else None, "n": int(v.size)}


def read_log(path: Path) -> list[can.Message]:
    """The data frames of a bus log, up to its first line that does not parse: a recorder
    killed hard, or stopped by a full disk, leaves its last line cut short."""
    frames = []
    with can.LogReader(str(path)) as reader:
        lines = iter(reader)
        while True:
            try:
                m = next(lines)
            except (StopIteration, ValueError):  # the end, or a line cut short
                break
            if not m.is_error_frame:
                frames.append(m)
    return frames


def bus_timing(frames: list[can.Message], codec: RigCodec) -> dict:
    """Per message: frames seen, rate against the DBC's, period jitter; plus latency."""
    by_id: dict[int, list[can.Message]] = defaultdict(list)
    for m in frames:
        by_id[frame_key(m)].append(m)
    per_msg = {}
    for name in codec.message_names():
        seen = by_id.get(codec.frame_id(name), [])
        cycle = codec.cycle_time_s(name)
        ts = np.array([m.timestamp for m in seen])
        event = codec.is_event(name)  # an on-change restbus message: no rate to hold it to
        entry = {"seen_on_bus": len(seen), "cycle_ms": None if event else cycle * 1e3}
        if ts.size >= 2 and not event:
            span = ts[-1] - ts[0]
            entry["rate_hz"] = (ts.size - 1) / span if span > 0 else None
            entry["rate_vs_dbc"] = entry["rate_hz"] * cycle if entry["rate_hz"] else None
            entry["period_jitter"] = _stats_ms(list(np.diff(ts) - cycle))
        per_msg[name] = entry
    return {"messages": per_msg, "sensor_to_command_latency": _latency(frames, codec)}


def latency_samples(frames: list[can.Message], codec: RigCodec) -> list[tuple[int, float]]:
    """(index in ``frames`` of a WHEEL_SPEEDS, seconds to the first later BRAKE_TORQUE_CMD with
    the same alive counter): the controller answers a period's sensors with that period's
    counter. The counter's place is the codec's to know (a signal map moves it)."""
    sensor_id, command_id = codec.frame_id("WHEEL_SPEEDS"), codec.frame_id("BRAKE_TORQUE_CMD")
    sensors = [(i, m, n) for i, m in enumerate(frames) if frame_key(m) == sensor_id and (n := codec.counter(m)) is not None]
    commands = [(m, n) for m in frames if frame_key(m) == command_id and (n := codec.counter(m)) is not None]
    out, j = [], 0
    for i, s, c in sensors:
        while j < len(commands) and commands[j][0].timestamp < s.timestamp:
            j += 1
        for cmd, n in commands[j : j + 4]:
            if n == c:
                out.append((i, cmd.timestamp - s.timestamp))
                break
    return out


def _latency(frames: list[can.Message], codec: RigCodec) -> dict:
    lat = latency_samples(frames, codec)
    sensors = sum(1 for m in frames if frame_key(m) == codec.frame_id("WHEEL_SPEEDS") and codec.counter(m) is not None)
    return {**_stats_ms([s for _, s in lat]), "unanswered": sensors - len(lat)}


def node_counts(stats: dict[str, dict], codec: RigCodec) -> dict:
    """Per message: sent by its sender, received and rejected (by reason) by each receiver."""
    out = {}
    for name in codec.message_names():
        entry = {"sent": sum(s.get("sent", {}).get(name, 0) for s in stats.values()),
                 "announced": sum(s.get("announced", {}).get(name, 0) for s in stats.values()),
                 "received": {}, "rejected": {}}  # fmt: skip
        for node, s in stats.items():
            if name in s.get("supervision", {}):
                entry["received"][node] = s.get("received", {}).get(name, 0)
                entry["rejected"][node] = s.get("rejected", {}).get(name, {})
        out[name] = entry
    return out


# what each node saw of the bus beyond its messages: a second sender on its ids, stray ids,
# error frames, and sends the transmit queue refused
BUS_HEALTH = ("foreign_senders", "unknown_ids", "error_frames", "tx_retries", "tx_dropped", "kernel_filter", "saturated")


def node_stats(out_dir: Path, run_id: str | None) -> dict[str, dict]:
    """nodes/*.json of this run: a file another run left (another id, or none) is not read."""
    stats = {}
    for p in sorted((Path(out_dir) / "nodes").glob("*.json")):
        try:
            data = json.loads(p.read_text())
        except (OSError, ValueError):
            continue  # a node killed mid-write: atomic writes leave no half file, but be sure
        if run_id is None or data.get("run_id") == run_id:
            stats[p.stem] = data
    return stats


def run_timing(out_dir: Path, codec: RigCodec, mode: str, bus: str, run_id: str | None = None) -> dict:
    """From the nodes' files (``nodes/*.json`` of this run) and the recorder's ``bus.log``."""
    out_dir = Path(out_dir)
    stats = node_stats(out_dir, run_id)
    timing: dict = {"mode": mode, "bus": bus, "nodes": sorted(stats), "per_message": node_counts(stats, codec)}
    log = out_dir / "bus.log"
    if log.exists():
        bt = bus_timing(read_log(log), codec)
        for name, entry in bt["messages"].items():
            timing["per_message"][name].update(entry)
        timing["sensor_to_command_latency"] = bt["sensor_to_command_latency"]
    timing["bus_health"] = {node: {k: s.get(k) for k in BUS_HEALTH} for node, s in stats.items()}
    plant = stats.get("plant", {})
    timing["plant_startup_s"] = plant.get("startup_s")
    timing["plant_deadline_misses"] = plant.get("deadline_misses")
    timing["plant_realtime_priority"] = plant.get("realtime_priority")  # SCHED_FIFO granted (None in lockstep)
    timing["plant_command_timeouts"] = plant.get("command_timeouts")
    ctrl = stats.get("ctrl", {})
    timing["controller"] = {k: ctrl.get(k) for k in ("controller", "periods", "safe_periods", "solver_fallbacks",
                                                     "solve_time_p50_us", "solve_time_p99_us", "solve_time_max_us",
                                                     "steps_over_period", "controller_error", "controller_failed_at_s",
                                                     "commands_limited")}  # fmt: skip
    return timing
