"""``bus.mf4``: a run's bus log as ASAM MDF 4 with the DBC embedded, the measurement format CANape,
CANalyzer and asammdf read.

The candump ``bus.log`` stays the crash-safe primary: python-can's MF4 writer keeps the file in
memory until it is stopped, so a writer killed mid-run loses it all. The MF4 is made from the log
once the run has ended (``hil run``, ``hil record --out X.mf4``) or afterwards from whatever the log
holds (``hil export RUN --mf4``, for a run that was killed). It is written beside its final name and
renamed, so a ``bus.mf4`` is always whole.
"""

from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path

from hil.artefacts.folder import replace_with
from hil.artefacts.timing import read_log
from hil.errors import HilError

MISSING = "asammdf is not installed (python-can's mf4 extra: pip install 'python-can[mf4]')"


def _bulk(writer, frames: list) -> list:
    """The data frames in one append to the writer's data-frame group, the fields python-can's
    per-frame path fills, as arrays; returns the frames left for that path (remote frames, or all
    of them where python-can's writer is not laid out as 4.6's: group 0, ``_mdf``). Per frame,
    python-can's own path costs 130-210 us: 3-4 s at the end of a full run."""
    import numpy as np
    from can.util import channel2int, len2dlc

    mf4 = _mf4_module()
    data = [f for f in frames if not f.is_remote_frame]
    dtype = getattr(mf4, "STD_DTYPE", None)
    if not data or dtype is None:
        return frames
    rows = np.zeros(len(data), dtype=dtype)
    rows["CAN_DataFrame.ID"] = [f.arbitration_id for f in data]
    rows["CAN_DataFrame.IDE"] = [int(f.is_extended_id) for f in data]
    rows["CAN_DataFrame.Dir"] = [0 if f.is_rx else 1 for f in data]
    rows["CAN_DataFrame.BusChannel"] = [channel2int(f.channel) or 0 for f in data]
    rows["CAN_DataFrame.DataLength"] = [len(f.data) for f in data]
    rows["CAN_DataFrame.DLC"] = [len2dlc(f.dlc) if f.is_fd else f.dlc for f in data]
    rows["CAN_DataFrame.EDL"] = [int(f.is_fd) for f in data]
    rows["CAN_DataFrame.BRS"] = [int(f.is_fd and f.bitrate_switch) for f in data]
    rows["CAN_DataFrame.ESI"] = [int(f.is_fd and f.error_state_indicator) for f in data]
    payload = rows["CAN_DataFrame.DataBytes"]
    for i, f in enumerate(data):
        payload[i, : len(f.data)] = np.frombuffer(bytes(f.data), dtype=np.uint8)
    times = np.asarray([f.timestamp for f in data], dtype="<f8") - writer._start_time
    writer._mdf.extend(0, [(times, None), (rows, None)])
    return [f for f in frames if f.is_remote_frame]


def write_wire_dbc(codec, path: Path) -> Path:
    """The bus as a codec under a signal map runs it (the supplier's frames under the rig's
    names, both DBCs' attributes kept) as a DBC file: the one ``write_mf4`` embeds for it."""
    from hil.artefacts.folder import write_text

    return write_text(codec.db.as_dbc_string(), path)


def available() -> bool:
    try:
        import asammdf  # noqa: F401
    except ImportError:
        return False
    return True


def _mf4_module():
    """python-can's MF4 module, usable: a node imports python-can with asammdf hidden
    (hil.cli), which leaves the module without it; it is loaded again once asammdf is there."""
    import importlib

    from can.io import mf4

    if getattr(mf4, "asammdf", None) is None and available():
        mf4 = importlib.reload(mf4)
    return mf4


def write_mf4(log: Path, out: Path, dbc: Path | None) -> int:
    """``out`` (MDF 4.1, raw CAN frames in the bus-logging layout) from the frames of the candump
    ``log`` up to a line cut short; ``dbc`` embedded as an attachment, so asammdf and CANape decode
    the signals without being told where it is. Returns the frames written; RunIOError (from
    ``replace_with``) if the disk refuses, the file named and nothing half-written left behind."""
    if not available():
        raise HilError(f"cannot write {out}: {MISSING}")
    mf4 = _mf4_module()
    frames = read_log(Path(log))

    def write(tmp: Path) -> None:
        writer = mf4.MF4Writer(tmp, database=None if dbc is None else str(dbc))
        try:
            rest = frames
            if frames and hasattr(writer, "_start_time") and hasattr(writer, "_mdf"):  # python-can 4.6's layout
                # python-can starts the file's clock when the writer is made, which is after the
                # run: every time would be negative. The first frame's time is the measurement's start.
                first = frames[0].timestamp
                writer._mdf.header.start_time = datetime.fromtimestamp(first, tz=timezone.utc)
                writer._start_time = writer.last_timestamp = first
                rest = _bulk(writer, frames)
            for frame in rest:
                writer.on_message_received(frame)
        finally:
            writer.stop()  # the whole file is written here

    replace_with(Path(out), write)
    return len(frames)
