"""Reading a recording back: what the tests and ``hil snapshot`` check a file by."""

from __future__ import annotations

import os
import subprocess
from collections import defaultdict
from pathlib import Path

from hil.recording.viewer import viewer_binary


def stores(path: Path) -> dict[str, list]:
    """{"recordings": [...], "blueprints": [...]}: each an entry with application_id and
    recording_id."""
    from rerun.chunk import RrdReader

    r = RrdReader(str(path))
    return {"recordings": r.recordings(), "blueprints": r.blueprints()}


def entity_rows(path: Path, *, static: bool = False) -> dict[str, int]:
    """Rows on a timeline per entity path (without the leading '/') of the file's first
    recording; with ``static``, the static rows instead. Works on a file cut short, up to its
    last complete message."""
    from rerun.chunk import RrdReader

    rows: dict[str, int] = defaultdict(int)
    for chunk in RrdReader(str(path)).stream():
        if chunk.is_static == static:
            rows[str(chunk.entity_path).lstrip("/")] += chunk.num_rows
    return dict(rows)


def verify(path: Path) -> tuple[bool, str]:
    """``rerun rrd verify``: (passed, what it said)."""
    env = {**os.environ, "RERUN_ANALYTICS": "false"}
    p = subprocess.run([viewer_binary(), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=300, env=env)
    return p.returncode == 0, (p.stdout + p.stderr).strip()[-2000:]
