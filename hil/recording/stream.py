"""A process's rerun recording stream: a file sink, columns sent in batches, merging and
verifying files. The only place that calls rerun-sdk's logging API."""


from __future__ import annotations

import os
import uuid
from pathlib import Path

import numpy as np

APPLICATION_ID = "aog-hil-rig"
SIM_TIME = "sim_time"
WALL_TIME = "wall_time"
PERIOD = "period"
_SCALARS = "Scalars:scalars"  # the Scalars archetype's component, as rerun names it
CLOSE_TIMEOUT_S = 10.0  # a recording still not on disk after this long is not going to be
# rerun holds the interpreter for the whole of a send_record_batch (about 20 us an entity): in
# groups of this many a real-time node's main thread waits at most a few hundred microseconds
TABLE_GROUP = 8
LIVE_FLUSH_S = 3.0  # a live endpoint that has not taken the data by then is a lost view, not a lost run

_rr = None
streams_made = 0  # rerun streams this process has opened: a process that has one must not fork (hil.nodes.forked)


def rerun():
    """rerun-sdk, imported on first use, with its usage analytics off (the rig runs in CI and
    labs that must not phone home)."""
    global _rr
    if _rr is None:
        os.environ.setdefault("RERUN_ANALYTICS", "false")
        import rerun as rr

        _rr = rr
    return _rr


def new_recording_id() -> str:
    return uuid.uuid4().hex


class Recording:
    """One process's share of a run's recording: a file sink under the run's recording id.
    Nodes of one run each write their own file; ``merge`` joins them. ``prefix`` puts every
    entity under ``prefix/`` (``hil compare``: one per controller).

    ``live``, a gRPC proxy's URL (``hil.recording.live``), sends everything there too, on a
    stream of its own under the same recording id: rerun's sinks of one stream share one flush,
    whose first gRPC failure would read as the file's, so the file's stream never has a gRPC
    sink. A live endpoint that goes away is said once and dropped; the file goes on."""

    def __init__(self, path: Path | None, recording_id: str, live: str | None = None, *, prefix: str = ""):
        global streams_made
        rr = rerun()
        streams_made += 1
        self.path = None if path is None else Path(path)  # None: the live view only
        self.prefix = prefix.strip("/")
        self.live = None
        if live:
            self.live = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id, send_properties=False)
            self.live.connect_grpc(live)
        self.live_url = live
        self.stream = None
        if self.path is None:
            return
        self.stream = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id, send_properties=False)
        try:
            self.stream.save(str(self.path))
        except RuntimeError as exc:  # rerun: "Failed to encode LogMsg: Failed to write: No space left on device"
            from hil.errors import RunIOError

            _DEAD.append(self.stream)
            raise RunIOError(self.path, str(exc).rsplit(": ", 1)[-1]) from None

    def with_prefix(self, prefix: str) -> "Recording":
        """The same stream (and file), its entities under ``prefix/``."""
        other = object.__new__(Recording)
        other.path, other.stream, other.prefix = self.path, self.stream, prefix.strip("/")
        other.live, other.live_url = self.live, self.live_url
        return other

    def _streams(self) -> tuple:
        return tuple(s for s in (self.stream, self.live) if s is not None)

    def entity(self, path: str) -> str:
        return f"{self.prefix}/{path}" if self.prefix else path

    # -------------------------------------------------------------- columns
    def _indexes(self, t_s, wall_s=None, period=None) -> list:
        """The time columns, converted to arrow once (``table`` sends many entities on one)."""
        rr = rerun()
        idx = [rr.TimeColumn(SIM_TIME, duration=np.asarray(t_s, dtype=float))]
        if wall_s is not None:
            idx.append(rr.TimeColumn(WALL_TIME, timestamp=np.asarray(wall_s, dtype=float)))
        if period is not None:
            idx.append(rr.TimeColumn(PERIOD, sequence=np.asarray(period, dtype=np.int64)))
        return [_ArrowTime(c.timeline_name(), c.as_arrow_array()) for c in idx]

    def scalars(self, path: str, t_s, values, *, wall_s=None, period=None, indexes=None) -> None:
        """One time series: ``values`` per time in ``t_s`` (seconds of simulated time). Built
        as arrow directly, one value a row: rerun's ``Scalars.columns`` validates each call
        (about 50 us) and a run sends a hundred of them."""
        import pyarrow as pa

        values = np.asarray(values, dtype=np.float64)
        if values.size == 0:
            return
        rr = rerun()
        n = values.size
        offsets = np.arange(n + 1, dtype=np.int32)
        column = rr.ComponentColumn(rr.Scalars.descriptor_scalars(), _ArrowBatch(pa.array(values)), offsets=offsets)
        self._send(path, indexes or self._indexes(t_s, wall_s, period), [column])

    def table(self, paths: dict[str, str], series: dict[str, np.ndarray], t_s, **times) -> None:
        """Every column of ``series`` that ``paths`` names, each under its path, in one call:
        an arrow record batch whose columns carry their entity path, which rerun splits into
        one chunk per entity (a hundred entities in about 5 ms, against 10-15 ms one
        ``send_columns`` each); sent ``TABLE_GROUP`` entities a batch."""
        import pyarrow as pa

        n = len(t_s)
        if n == 0:
            return
        fields, arrays = [], []
        for index in self._indexes(t_s, times.get("wall_s"), times.get("period")):
            name = index.timeline_name()
            arrays.append(index.as_arrow_array())
            fields.append(pa.field(name, arrays[-1].type, metadata={b"rerun:kind": b"index", b"rerun:index_name": name.encode()}))
        offsets = pa.array(np.arange(n + 1, dtype=np.int32))
        for column, path in paths.items():
            if column not in series:
                continue
            entity = "/" + self.entity(path)
            arrays.append(pa.ListArray.from_arrays(offsets, pa.array(np.asarray(series[column], dtype=np.float64))))
            fields.append(pa.field(f"{entity}:{_SCALARS}", arrays[-1].type, metadata={
                b"rerun:kind": b"data", b"rerun:entity_path": entity.encode(), b"rerun:archetype": b"rerun.archetypes.Scalars",
                b"rerun:component": _SCALARS.encode(), b"rerun:component_type": b"rerun.components.Scalar"}))  # fmt: skip
        k = len(fields) - sum(1 for f in fields if f.metadata[b"rerun:kind"] == b"data")  # the index columns lead
        for i in range(k, len(fields), TABLE_GROUP):
            batch = pa.RecordBatch.from_arrays(arrays[:k] + arrays[i:i + TABLE_GROUP], schema=pa.schema(fields[:k] + fields[i:i + TABLE_GROUP]))
            for stream in self._streams():
                rerun().send_record_batch(batch, recording=stream)

    def texts(self, path: str, t_s, texts: list[str], levels: list[str] | str = "INFO", *, wall_s=None) -> None:
        if not texts:
            return
        rr = rerun()
        levels = [levels] * len(texts) if isinstance(levels, str) else levels
        self._send(path, self._indexes(t_s, wall_s), rr.TextLog.columns(text=texts, level=levels))

    def strips(self, path: str, t_s, strips: list[np.ndarray], *, color=None, radius: float | None = None) -> None:
        """One line strip per time (e.g. the MPC's prediction at each step). rerun's own column
        builder converts strip by strip (about 40 us each: 0.15 s for a run's predictions);
        here the arrow array is built from one block of points, with the component's own
        datatype, and handed to rerun as a ready batch."""
        if not strips:
            return
        import pyarrow as pa

        rr = rerun()
        lengths = np.fromiter((len(s) for s in strips), dtype=np.int32, count=len(strips))
        points = np.concatenate(strips).astype(np.float32).ravel()
        inner = pa.FixedSizeListArray.from_arrays(pa.array(points, type=pa.float32()), 2)
        offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32)
        batch = _ArrowBatch(pa.ListArray.from_arrays(pa.array(offsets), inner).cast(rr.components.LineStrip2DBatch._ARROW_DATATYPE))
        column = rr.ComponentColumn(rr.LineStrips2D.descriptor_strips(), batch)
        self._send(path, self._indexes(t_s), [column])
        if color is not None or radius is not None:
            self.static(path, rr.LineStrips2D.from_fields(colors=color, radii=radius))

    def points(self, path: str, t_s, xy: np.ndarray) -> None:
        """One point per time (the aircraft's trail)."""
        if len(xy) == 0:
            return
        rr = rerun()
        self._send(path, self._indexes(t_s), rr.Points2D.columns(positions=np.asarray(xy, dtype=float)))

    def poses(self, path: str, t_s, x_m, y_m, heading_rad) -> None:
        """A 2-D pose per time, as a transform of ``path``: its children move with it."""
        rr = rerun()
        n = len(t_s)
        translation = np.column_stack([x_m, y_m, np.zeros(n)])
        angles = np.asarray(heading_rad, dtype=float)
        quats = np.column_stack([np.zeros(n), np.zeros(n), np.sin(angles / 2), np.cos(angles / 2)])
        self._send(path, self._indexes(t_s), rr.Transform3D.columns(translation=translation, quaternion=quats))

    def _send(self, path: str, indexes: list, columns) -> None:
        for stream in self._streams():
            rerun().send_columns(self.entity(path), indexes=indexes, columns=columns, recording=stream)

    def static(self, path: str, archetype) -> None:
        for stream in self._streams():
            stream.log(self.entity(path), archetype, static=True)

    def blueprint(self, blueprint) -> None:
        for stream in self._streams():
            stream.send_blueprint(blueprint, make_active=True, make_default=True)

    def flush(self, timeout_s: float = CLOSE_TIMEOUT_S) -> None:
        """Bounded: a sink that cannot write (a full disk) must not hold its process for ever.
        RunIOError naming the file if rerun's writer gave up. The file first: a live view
        that stalls must not hold back what a killed node leaves on disk."""
        try:
            if self.stream is not None:
                self.stream.flush(timeout_sec=timeout_s)
        except RuntimeError as exc:  # rerun: "File-writer thread shut down prematurely", a time-out
            from hil.errors import RunIOError

            _DEAD.append(self.stream)
            raise RunIOError(self.path, f"rerun's file writer stopped ({exc})") from None
        self._flush_live()

    def close(self) -> None:
        # a writer that gave up (the flush raised) is left alone: rerun's disconnect then waits
        # on it for ever (seen on a full disk); the process ends without it (hil.cli.entry, _DEAD)
        self.flush()
        if self.stream is not None:
            self.stream.disconnect()
        if self.live is not None:
            self.live.disconnect()  # bounded by rerun: a last connection attempt of at most 5 s
            self.live = None

    def _flush_live(self) -> None:
        if self.live is None:
            return
        try:
            self.live.flush(timeout_sec=LIVE_FLUSH_S)
        except RuntimeError as exc:  # "gRPC connection severed", "unable to connect for 7s": the view only
            import sys

            goes_on = f"; the recording {self.path} goes on" if self.path else ""
            print(f"live view: {self.live_url} lost ({str(exc).split(', uri:')[0]}){goes_on}", file=sys.stderr, flush=True)
            _DEAD.append(self.live)  # not collected mid-run: rerun's __del__ would wait on it
            self.live = None  # never flushed again; the file's stream has everything


# Streams whose file writer gave up (a full disk), and live streams whose endpoint went away.
# rerun's RecordingStream.__del__ flushes and waits on the dead writer for ever (a lost gRPC
# endpoint: 5 s more), so a collected stream would hang its process wherever the garbage
# collector happened to drop it: they are kept here until the process ends without them
# (hil.cli.entry, os._exit once a writer failed).
_DEAD: list = []


def writer_failed() -> bool:
    """True once any recording's writer in this process gave up."""
    return bool(_DEAD)


class _ArrowTime:
    """A time column already in arrow form (what send_columns asks of an index)."""

    __slots__ = ("_name", "_array")

    def __init__(self, name: str, array):
        self._name, self._array = name, array

    def timeline_name(self) -> str:
        return self._name

    def as_arrow_array(self):
        return self._array


class _ArrowBatch:
    """A component batch already in arrow form (what rerun's ComponentColumn asks of a batch)."""

    __slots__ = ("_array",)

    def __init__(self, array):
        self._array = array

    def as_arrow_array(self):
        return self._array


def merge(parts: list[Path], out: Path) -> Path:
    """Join the nodes' files of one run into one (``rerun rrd merge``); files cut short by a
    killed node are read up to their last complete message."""
    import subprocess

    from hil.recording.viewer import viewer_binary

    parts = [p for p in parts if Path(p).exists() and Path(p).stat().st_size > 0]
    cmd = [viewer_binary(), "rrd", "merge", *map(str, parts), "-o", str(out)]
    env = {**os.environ, "RERUN_ANALYTICS": "false"}
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    if p.returncode != 0:
        from hil.errors import HilError

        raise HilError(f"rerun rrd merge failed ({p.returncode}): {p.stderr.strip()[-400:]}")
    return Path(out)

