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


def available() -> bool:
    try:
        import asammdf  # noqa: F401
    except ImportError:
        return False
    return True


def write_mf4(log: Path, out: Path, dbc: Path | None) -> int:
    """``out`` (MDF 4.1, raw CAN frames in the bus-logging layout) from the frames of the candump
    ``log`` up to a line cut short; ``dbc`` embedded as an attachment, so asammdf and CANape decode
    the signals without being told where it is. Returns the frames written; RunIOError (from
    ``replace_with``) if the disk refuses, the file named and nothing half-written left behind."""
    import can

    if not available():
        raise HilError(f"cannot write {out}: {MISSING}")
    frames = read_log(Path(log))

    def write(tmp: Path) -> None:
        writer = can.io.MF4Writer(tmp, database=None if dbc is None else str(dbc))
        if frames and hasattr(writer, "_start_time") and hasattr(writer, "_mdf"):
            # python-can starts the file's clock when the writer is made, which is after the run:
            # every time would be negative. The first frame's time is the measurement's start.
            first = frames[0].timestamp
            writer._mdf.header.start_time = datetime.fromtimestamp(first, tz=timezone.utc)
            writer._start_time = writer.last_timestamp = first
        try:
            for frame in frames:
                writer.on_message_received(frame)
        finally:
            writer.stop()  # the whole file is written here

    replace_with(Path(out), write)
    return len(frames)
