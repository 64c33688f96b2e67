"""Run folders that cannot lie: fresh for each run, written atomically, stamped with the run's id;
and the files a SIL run leaves in one (``hil.sil.outputs.write_run``: metrics.json, timeseries.csv, plot.png,
recording.rrd).

- ``check_writable``: ``--out`` must be a folder this process can create and write, checked
  before anything runs (a file as parent, a read-only or immutable folder: one line, exit 2).
- ``prepare``: a new or empty folder is used as it is; a folder an earlier hil run made (it
  holds ``MARKER``) has everything that run wrote removed first, so no file of the run before
  can be read as this run's; any other non-empty folder is refused unless ``force`` (then only
  the names a run writes are removed; the user's own files stay).
- ``write_json`` / ``write_text``: a temporary file in the same folder, then a rename: a reader
  (or a run killed mid-write) sees the old file or the new one, never half of one.
- Every JSON file a run writes carries ``run_id``; the run's combined files (``timing.json``,
  ``metrics.json``) take only node files with that id.
- ``lock``: while a run writes a folder it holds an advisory lock on ``LOCK`` in it (``flock``;
  ``hil run`` hands the same open file to its nodes, so it is held until the last of them has
  gone). A second run into the folder is refused at once, naming the run that holds it; the
  kernel drops the lock with the last process, so a killed run never leaves it behind.
- A write that fails (a full, read-only or failing disk) raises ``RunIOError`` naming the file.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import shutil
import tempfile
import time
import uuid
from pathlib import Path
from typing import TYPE_CHECKING

from hil.errors import ConfigError, RunIOError

if TYPE_CHECKING:
    import numpy as np

MARKER = ".hil-run.json"
LOCK = ".hil-run.lock"
RESERVE = ".hil-reserve"  # hil run's room for its last files (hil.nodes.launcher), removed as they are written
RESTBUS_MAP = "restbus_map.toml"  # hil run --restbus DBC:NODE: the signal map it ran on (hil.config.restbus_dbc)
WIRE_DBC = "bus.dbc"  # a mapped run's bus as it ran (the rig's names on the supplier's frames), in its bus.mf4
RESERVE_BYTES = 1 << 20  # timing.json, metrics.json and plot.png take about 200 kB
# everything a run (hil run, sil, compare, sweep-m) writes at the top of its folder
OWNED = frozenset({
    MARKER, RESERVE, "metrics.json", "timing.json", "bus.log", "bus.mf4", WIRE_DBC, RESTBUS_MAP, "timeseries.csv",
    "timeseries.parquet", "plot.png", "recording.rrd", "nodes", "logs",
    "recordings", "compare.md", "compare.png", "sweep_m.csv", "sweep_m.md", "sweep_m.png", "faults.json", "faults.md",
    "campaign.json", "cases", "results.parquet", "results.csv", "summary.md", "max_abs_lateral.png", "exit_share.png",
    "exit_share_by_axis.png",
})  # fmt: skip


def new_run_id() -> str:
    return uuid.uuid4().hex


def check_writable(path: Path, option: str = "--out") -> Path:
    """Refuse, before any work, a run folder that cannot be created or written."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ConfigError(option, "out", "a folder to write (new or existing)", f"{path} (an existing file)")
    missing = []  # made for the check and taken away again: a refused run leaves nothing
    existing = path
    while not existing.exists():
        missing.append(existing)
        existing = existing.parent
    if not existing.is_dir():
        raise ConfigError(option, "out", "a folder path whose parents are folders", f"{path} ({existing} is a file)")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".hil-write-check-"):
            pass
    except OSError as exc:
        raise ConfigError(option, "out", "a folder this process can write", f"{path} ({exc.strerror or exc})") from None
    finally:
        for d in missing:
            try:
                d.rmdir()
            except OSError:
                pass
    _refuse_if_locked(path, option)
    return path


def _refuse_if_locked(path: Path, option: str) -> None:
    """A folder another run holds is refused before any work (the lock itself is taken by
    ``prepare``): a shared probe, so that two checks never refuse each other."""
    try:
        fd = os.open(Path(path) / LOCK, os.O_RDONLY)
    except OSError:
        return  # no lock file: no run has written here
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        if Path(path).resolve() not in _HELD:
            raise ConfigError(option, "out", "a folder no other run is writing", f"{path} (held by {_holder(fd)})") from None
    finally:
        os.close(fd)


_HELD: dict[Path, int] = {}  # folder -> the open lock file this process holds on it


def lock(path: Path, *, run_id: str, command: str, option: str = "--out") -> int:
    """Take ``path``'s run lock for this process (see the module docstring); returns its file
    descriptor (to hand to child processes). ConfigError naming the holder if another run has
    it. The same process locking the same folder again (commands called one after another
    from Python) replaces its earlier lock."""
    key = Path(path).resolve()
    release(key)
    lock_file = key / LOCK
    try:
        fd = os.open(lock_file, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise RunIOError(lock_file, exc) from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        holder = _holder(fd)
        os.close(fd)
        if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
            raise RunIOError(lock_file, exc) from None
        raise ConfigError(option, "out", "a folder no other run is writing", f"{path} (held by {holder})") from None
    text = json.dumps({"run_id": run_id, "pid": os.getpid(), "command": command, "started_unix_s": time.time()})
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, text.encode() + b"\n", 0)
    except OSError:
        pass  # a full disk: the lock holds all the same; a refused run then names no holder
    _HELD[key] = fd
    return fd


def _holder(fd: int) -> str:
    try:
        info = json.loads(os.pread(fd, 4096, 0) or b"{}")
        return f"run {info['run_id']}, pid {info['pid']}: {info['command']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "another run (its lock file says no more)"


def held_lock(path: Path) -> int | None:
    """The descriptor of this process's lock on ``path``, if it holds one."""
    return _HELD.get(Path(path).resolve())


def forget_held() -> None:
    """Forget every lock without closing it: in a child forked from the holder, whose copies of
    the descriptors are not its own to give up."""
    _HELD.clear()


def release(path: Path | None = None) -> None:
    """Drop this process's lock on ``path`` (None: every folder it holds)."""
    for key in [Path(path).resolve()] if path is not None else list(_HELD):
        fd = _HELD.pop(key, None)
        if fd is not None:
            os.close(fd)


def _remove(entry: Path) -> None:
    if entry.is_dir() and not entry.is_symlink():
        shutil.rmtree(entry)
    else:
        entry.unlink()


def prepare(path: Path, *, run_id: str, command: str, force: bool = False, option: str = "--out") -> Path:
    """Lock ``path``, make it this run's folder (see the module docstring) and stamp it."""
    path = check_writable(path, option)
    path.mkdir(parents=True, exist_ok=True)
    lock(path, run_id=run_id, command=command, option=option)
    entries = [e for e in path.iterdir() if not e.name.startswith(".hil-write-check-") and e.name not in (LOCK, RESERVE)]
    ours = (path / MARKER).exists()
    if entries and not ours and not force:
        raise ConfigError(option, "out", "a new or empty folder, or one an earlier hil run wrote (else --force)",
                          f"{path} ({len(entries)} entries hil did not write)")  # fmt: skip
    for e in entries:
        # a run's own names; and subfolders holding a run (hil compare's per-controller folders)
        if e.name in OWNED or (ours and e.is_dir() and (e / MARKER).exists()):
            _remove(e)
    write_json({"run_id": run_id, "command": command, "started_unix_s": time.time()}, path / MARKER)
    return path


def write_text(text: str, path: Path) -> Path:
    def write(tmp: Path) -> None:
        with open(tmp, "w") as fh:
            fh.write(text)

    return replace_with(path, write, suffix=".tmp")


def write_json(data: dict, path: Path, run_id: str | None = None) -> Path:
    """``data`` (with ``run_id`` first, if given) as JSON, atomically."""
    if run_id is not None:
        data = {"run_id": run_id, **{k: v for k, v in data.items() if k != "run_id"}}
    return write_text(json.dumps(data, indent=2) + "\n", path)


_UMASK = os.umask(0)
os.umask(_UMASK)  # read once: the process's umask, as open() would apply it


def replace_with(path: Path, write, *, suffix: str | None = None) -> Path:
    """Atomically replace ``path`` by what ``write(tmp_path)`` writes (a CSV, a PNG...);
    RunIOError naming ``path`` if the disk refuses (the old file, if any, stays)."""
    path = Path(path)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix if suffix is None else suffix)
        os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp makes 0600; a run's files are for whoever may read its folder
        os.close(fd)
        write(Path(tmp))
        os.replace(tmp, path)
    except OSError as exc:
        _discard(tmp)
        raise RunIOError(path, exc) from None
    except BaseException:
        _discard(tmp)
        raise
    return path


def _discard(tmp: str | None) -> None:
    if tmp is not None:
        try:
            Path(tmp).unlink(missing_ok=True)
        except OSError:
            pass


# ---------------------------------------------------------------------------------- a run's files
def write_timeseries(series: dict[str, np.ndarray], path: Path) -> Path:
    """``path`` (CSV, for any tool) and the same table as parquet beside it (full precision, typed
    columns: pandas, polars, asammdf, MATLAB's parquetread)."""
    import csv

    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    def write(tmp: Path) -> None:
        names = list(series)
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            w.writerows(zip(*(np.round(series[n], 9).tolist() for n in names), strict=True))

    replace_with(path, write)
    table = pa.table({n: np.asarray(series[n], dtype=float) for n in series})
    replace_with(Path(path).with_suffix(".parquet"), lambda tmp: pq.write_table(table, tmp))
    return path


def read_timeseries(path: Path) -> dict[str, np.ndarray]:
    import numpy as np

    table = np.genfromtxt(path, delimiter=",", names=True)
    return {name: np.atleast_1d(table[name]) for name in table.dtype.names}


def reserve(out: Path, keep: bool = True) -> None:
    """Keep RESERVE_BYTES of the disk for the run's own last files (a file made at the start,
    removed before they are written): a disk that the nodes fill still takes timing.json and
    metrics.json saying ``io_error`` and why. Where the room is not there, nothing is kept."""
    path = out / RESERVE
    try:
        if not keep:
            path.unlink(missing_ok=True)
            return
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.posix_fallocate(fd, 0, RESERVE_BYTES)
        finally:
            os.close(fd)
    except OSError:
        try:
            path.unlink(missing_ok=True)
        except OSError:
            pass
