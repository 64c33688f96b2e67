"""Where rerun's viewer executable is: what the recording's writer (``rerun rrd verify``), the
renderer, the reader and the live view all start. A module of its own below them."""

from __future__ import annotations

from pathlib import Path

from hil.errors import HilError


def viewer_binary() -> str:
    """The viewer executable that ships in rerun-sdk's wheel (the ``rerun`` on PATH is a
    Python wrapper around it, and may not be on PATH in a venv)."""
    import rerun_cli

    exe = Path(rerun_cli.__file__).with_name("rerun")
    if not exe.exists():
        raise HilError(f"rerun's viewer is missing from rerun-sdk ({exe}); reinstall the project (./rig)")
    return str(exe)
