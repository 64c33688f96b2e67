"""The bus in the recording, from the recorder's log: every decoded signal, the raw frames,
rejected frames with their reason, each message's period and the sensor-to-command latency.

Built from ``bus.log`` rather than inside the recorder's receive loop: the log is what the
recorder wrote (flushed every 0.5 s), so the bus part survives a recorder killed hard, and
the recorder's loop stays a plain tap. Simulated time of a frame: the control period it falls
in, counted from the plant's WHEEL_SPEEDS alive counter (a lost period still advances it, as
the controller counts); ``wall_time`` is the recorder's own receive stamp.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import can
import numpy as np

from hil.artefacts.timing import latency_samples, read_log
from hil.bus.codec import RigCodec, frame_key, id_text
from hil.recording.stream import Recording

SENSOR_CLOCK = "WHEEL_SPEEDS"


def frame_text(msg: can.Message, name: str | None, counter: int | None) -> str:
    data = " ".join(f"{b:02X}" for b in msg.data)
    what = name or "unknown id"
    ctr = f" ctr {counter}" if counter is not None else ""
    fd = " FD" if msg.is_fd else ""
    return f"{id_text(frame_key(msg))} [{len(msg.data)}{fd}] {data}  {what}{ctr}"


def sim_times(frames: list[can.Message], codec: RigCodec, period_s: float) -> np.ndarray:
    """Each frame's control period start, from the sensor frames' counter as they pass."""
    clock_id = codec.frame_id(SENSOR_CLOCK)
    k, last = -1, None
    out = np.zeros(len(frames))
    for i, m in enumerate(frames):
        if frame_key(m) == clock_id:
            c = codec.counter(m)
            if c is not None and c != last:
                k += 1 if last is None else ((c - last) % 16 or 16)
                last = c
        out[i] = max(k, 0) * period_s
    return out


def log_bus(rec: Recording, log_path: Path, codec: RigCodec, *, period_s: float) -> int:
    """Log the whole bus log; returns the number of frames."""
    frames = read_log(log_path)
    if not frames:
        return 0
    t_sim = sim_times(frames, codec, period_s)
    wall = np.array([m.timestamp for m in frames])
    values: dict[tuple[str, str], list] = defaultdict(list)
    by_name: dict[str, list[int]] = defaultdict(list)
    texts, rejected, rejected_t, rejected_w = [], [], [], []
    for i, m in enumerate(frames):
        d = codec.decode(m)
        texts.append(frame_text(m, d.name, d.counter))
        if d.reason is not None:
            rejected.append(f"{frame_text(m, d.name, d.counter)}: rejected, {d.reason}")
            rejected_t.append(t_sim[i])
            rejected_w.append(wall[i])
            continue
        by_name[d.name].append(i)
        for sig, v in d.values.items():
            values[(d.name, sig)].append((i, v))
    for (msg, sig), iv in values.items():
        idx = np.array([i for i, _ in iv])
        rec.scalars(f"bus/{msg}/{sig}", t_sim[idx], [v for _, v in iv], wall_s=wall[idx])
    rec.texts("bus/frames", t_sim, texts, "DEBUG", wall_s=wall)
    rec.texts("bus/rejected", np.array(rejected_t), rejected, "WARN", wall_s=np.array(rejected_w) if rejected_w else None)
    for name, idx in by_name.items():
        if len(idx) >= 2:
            idx = np.array(idx)
            rec.scalars(f"bus/timing/period_ms/{name}", t_sim[idx[1:]], np.diff(wall[idx]) * 1e3, wall_s=wall[idx[1:]])
    lat = latency_samples(frames, codec)
    if lat:
        i, ms = zip(*((i, s * 1e3) for i, s in lat), strict=True)
        rec.scalars("bus/timing/latency_ms/sensor_to_command", t_sim[list(i)], ms, wall_s=wall[list(i)])
    return len(frames)
