"""A PNG of a recording's default layout, without a display; and opening the viewer.

rerun's viewer renders headless (``rr.Viewer.spawn(headless=True)``) on Mesa's software Vulkan
driver (lavapipe: Debian's ``mesa-vulkan-drivers libvulkan1``), no X server needed: it opens
the file with its stored blueprint, the time cursor is set through the viewer's API (the
blueprint has no cursor), and it saves what it painted. About 1-2 s for a run's recording on
2 cores, 300-600 MiB for the viewer. ``use_viewer_catalog`` is turned off, or the viewer loads
chunks lazily and the picture misses data.
"""

from __future__ import annotations

import glob
import os
import shutil
import socket
import time
from pathlib import Path

from hil.errors import HilError
from hil.recording.stream import SIM_TIME, rerun
from hil.recording.viewer import viewer_binary

LAVAPIPE = "/usr/share/vulkan/icd.d/lvp_icd.*.json"
LOAD_TIMEOUT_S = 60.0
SETTLE_S = 0.4  # the layout's plots animate into their ranges for a few frames


def software_vulkan() -> str | None:
    """The lavapipe driver's manifest, or None where Mesa's Vulkan drivers are not installed."""
    found = sorted(glob.glob(LAVAPIPE))
    return found[0] if found else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def render(rrd: Path, png: Path, *, time_s: float | None = None, size: tuple[int, int] = (1800, 1050)) -> Path:
    """Render ``rrd`` with its default layout to ``png``, the time cursor at ``time_s`` (the end
    of the run when None). Raises HilError with the reason when the viewer cannot render here."""
    icd = software_vulkan()
    if icd is None and not os.environ.get("VK_ICD_FILENAMES"):
        raise HilError("no Vulkan driver for the headless viewer: install Debian's mesa-vulkan-drivers libvulkan1")
    env_before = {k: os.environ.get(k) for k in ("VK_ICD_FILENAMES", "WGPU_BACKEND", "RERUN_ANALYTICS")}
    os.environ.setdefault("VK_ICD_FILENAMES", icd or "")
    os.environ.setdefault("WGPU_BACKEND", "vulkan")
    os.environ["RERUN_ANALYTICS"] = "false"
    rr = rerun()
    viewer = None
    try:
        viewer = rr.Viewer.spawn(headless=True, port=_free_port(), hide_welcome_screen=True,
                                 executable_path=viewer_binary(), extra_args=["--window-size", f"{size[0]}x{size[1]}"])  # fmt: skip
        viewer.set_settings({"show_notification_toasts": False, "use_viewer_catalog": False})
        viewer.open(str(Path(rrd).resolve()))
        deadline = time.monotonic() + LOAD_TIMEOUT_S
        while True:
            state = viewer.get_state()
            if state.recordings and not state.loading:
                break
            if time.monotonic() > deadline:
                raise HilError(f"{rrd}: the viewer had not loaded it after {LOAD_TIMEOUT_S:.0f} s")
            time.sleep(0.05)
        if time_s is None:
            viewer.set_time(SIM_TIME, play_state="paused")
        else:
            viewer.set_time(SIM_TIME, duration=float(time_s), play_state="paused")
        time.sleep(SETTLE_S)
        png = Path(png).resolve()
        png.parent.mkdir(parents=True, exist_ok=True)
        viewer.save_screenshot(str(png))
    except HilError:
        raise
    except Exception as exc:  # noqa: BLE001 - the viewer's failures come in many types; say which
        raise HilError(f"the headless viewer could not render {rrd}: {type(exc).__name__}: {exc}") from exc
    finally:
        if viewer is not None:
            try:
                viewer.quit()
            except Exception:  # noqa: BLE001 - already gone
                pass
        for k, v in env_before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    if not png.exists() or png.stat().st_size == 0:
        raise HilError(f"the viewer wrote no picture to {png}")
    return png


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def open_command(rrd: Path) -> list[str]:
    """The command that opens the viewer on ``rrd``."""
    exe = shutil.which("rerun") or viewer_binary()
    return [exe, str(rrd)]
