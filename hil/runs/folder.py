"""Run folders that cannot lie: fresh for each run, written atomically, stamped with the run's id.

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
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
import uuid
from pathlib import Path

from hil.errors import ConfigError

MARKER = ".hil-run.json"
# everything a run (hil run, sil, compare, sweep-m) writes at the top of its folder
OWNED = frozenset({
    MARKER, "metrics.json", "timing.json", "bus.log", "timeseries.csv", "plot.png", "recording.rrd", "nodes", "logs",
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
    return path


def _remove(entry: Path) -> None:
    if entry.is_dir() and not entry.is_symlink():
        shutil.rmtree(entry)
    else:
        entry.unlink()


def prepare(path: Path, *, run_id: str, command: str, force: bool = False, option: str = "--out") -> Path:
    """Make ``path`` this run's folder (see the module docstring) and stamp it."""
    path = check_writable(path, option)
    path.mkdir(parents=True, exist_ok=True)
    entries = [e for e in path.iterdir() if not e.name.startswith(".hil-write-check-")]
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
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_json(data: dict, path: Path, run_id: str | None = None) -> Path:
    """``data`` (with ``run_id`` first, if given) as JSON, atomically."""
    if run_id is not None:
        data = {"run_id": run_id, **{k: v for k, v in data.items() if k != "run_id"}}
    return write_text(json.dumps(data, indent=2) + "\n", path)


def replace_with(path: Path, write) -> Path:
    """Atomically replace ``path`` by what ``write(tmp_path)`` writes (a CSV, a PNG...)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path



def add_out_arguments(p, *, out_help: str = "run folder to write") -> None:
    p.add_argument("--out", type=Path, required=True, help=out_help)
    p.add_argument("--force", action="store_true",
                   help="use --out even if it holds files hil did not write (only the names a run writes are replaced)")


def prepare_out(args, command: str) -> str:
    """Prepare ``args.out`` for a new run (``--force`` as given); returns the run's id."""
    run_id = new_run_id()
    prepare(args.out, run_id=run_id, command=command, force=getattr(args, "force", False))
    return run_id
