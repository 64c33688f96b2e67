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

_rr = None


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
    entity under ``prefix/`` (``hil compare``: one per controller)."""

    def __init__(self, path: Path, recording_id: str, *, prefix: str = ""):
        rr = rerun()
        self.path = Path(path)
        self.prefix = prefix.strip("/")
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
        return other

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
        rr.send_columns(self.entity(path), indexes=indexes or self._indexes(t_s, wall_s, period), columns=[column],
                        recording=self.stream)  # fmt: skip

    def table(self, paths: dict[str, str], series: dict[str, np.ndarray], t_s, **times) -> None:
        """Every column of ``series`` that ``paths`` names, each under its path, in one call:
        an arrow record batch whose columns carry their entity path, which rerun splits into
        one chunk per entity (a hundred entities in about 5 ms, against 10-15 ms one
        ``send_columns`` each)."""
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
        if all(f.metadata[b"rerun:kind"] == b"index" for f in fields):
            return
        rerun().send_record_batch(pa.RecordBatch.from_arrays(arrays, schema=pa.schema(fields)), recording=self.stream)

    def texts(self, path: str, t_s, texts: list[str], levels: list[str] | str = "INFO", *, wall_s=None) -> None:
        if not texts:
            return
        rr = rerun()
        levels = [levels] * len(texts) if isinstance(levels, str) else levels
        rr.send_columns(self.entity(path), indexes=self._indexes(t_s, wall_s),
                        columns=rr.TextLog.columns(text=texts, level=levels), recording=self.stream)  # fmt: skip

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
        rr.send_columns(self.entity(path), indexes=self._indexes(t_s), columns=[column], recording=self.stream)
        if color is not None or radius is not None:
            self.static(path, rr.LineStrips2D.from_fields(colors=color, radii=radius))

    def points(self, path: str, t_s, xy: np.ndarray) -> None:
        """One point per time (the aircraft's trail)."""
        if len(xy) == 0:
            return
        rr = rerun()
        rr.send_columns(self.entity(path), indexes=self._indexes(t_s),
                        columns=rr.Points2D.columns(positions=np.asarray(xy, dtype=float)), recording=self.stream)  # fmt: skip

    def poses(self, path: str, t_s, x_m, y_m, heading_rad) -> None:
        """A 2-D pose per time, as a transform of ``path``: its children move with it."""
        rr = rerun()
        n = len(t_s)
        translation = np.column_stack([x_m, y_m, np.zeros(n)])
        angles = np.asarray(heading_rad, dtype=float)
        quats = np.column_stack([np.zeros(n), np.zeros(n), np.sin(angles / 2), np.cos(angles / 2)])
        rr.send_columns(self.entity(path), indexes=self._indexes(t_s),
                        columns=rr.Transform3D.columns(translation=translation, quaternion=quats), recording=self.stream)  # fmt: skip

    def static(self, path: str, archetype) -> None:
        self.stream.log(self.entity(path), archetype, static=True)

    def blueprint(self, blueprint) -> None:
        self.stream.send_blueprint(blueprint, make_active=True, make_default=True)

    def flush(self, timeout_s: float = CLOSE_TIMEOUT_S) -> None:
        """Bounded: a sink that cannot write (a full disk) must not hold its process for ever.
        RunIOError naming the file if rerun's writer gave up."""
        try:
            self.stream.flush(timeout_sec=timeout_s)
        except RuntimeError as exc:  # rerun: "File-writer thread shut down prematurely", a time-out
            from hil.errors import RunIOError

            _DEAD.append(self.stream)
            raise RunIOError(self.path, f"rerun's file writer stopped ({exc})") from None

    def close(self) -> None:
        # a writer that gave up (the flush raised) is left alone: rerun's disconnect then waits
        # on it for ever (seen on a full disk); the process ends without it (hil.cli.entry, _DEAD)
        self.flush()
        self.stream.disconnect()


# Streams whose file writer gave up (a full disk). rerun's RecordingStream.__del__ flushes and
# waits on the dead writer for ever, so a collected stream would hang its process wherever the
# garbage collector happened to drop it: they are kept here until the process ends without
# them (hil.cli.entry, os._exit once a writer failed).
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

    from hil.recording.render import viewer_binary

    parts = [p for p in parts if Path(p).exists() and Path(p).stat().st_size > 0]
    cmd = [viewer_binary(), "rrd", "merge", *map(str, parts), "-o", str(out)]
    env = {**os.environ, "RERUN_ANALYTICS": "false"}
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    if p.returncode != 0:
        from hil.errors import HilError

        raise HilError(f"rerun rrd merge failed ({p.returncode}): {p.stderr.strip()[-400:]}")
    return Path(out)

