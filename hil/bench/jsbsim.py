"""JSBSim's bundled 737 rolling out on the runway: the reference real-time factor of ``hil bench``.

The rollout: the 737 on the ground (JSBSim's ground trim, ``do_trim(2)``, settles it on its
gear, weight on all three wheels) at 72 m/s along the runway, no wind, both engines running at
idle (throttle 0), both main-gear brakes fully applied from the first step, run at JSBSim's own
default rate (``simulation/dt``, 1/120 s) until the ground speed is below 1 m/s or 120 s have
passed. Only the loop of ``run()`` calls is timed (with the one property read a step the stop
condition needs); loading the model, the initial conditions and the trim are timed apart.

The model is the package's ``aircraft/737/737.xml`` with its two ``<input port=...>`` elements
left out (a telnet and a UDP listener that ``run_ic`` would open on every interface, ports
5137 and 5139: on a shared machine a second bench would collide with the first, and a benchmark
has no business listening). Nothing else in the file changes; the engine and system files
come from the package unchanged.

JSBSim is an optional dependency (``pip install .[bench]``; the ``test`` extra has it too):
``available()`` says whether it imports.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
import time
from pathlib import Path

FT = 0.3048  # m per ft
MODEL = "737"
START_SPEED_MPS = 72.0
STOP_SPEED_MPS = 1.0
MAX_TIME_S = 120.0
GROUND_TRIM = 2  # JSBSim's FGTrim mode tGround
IO_PERIOD_S = 0.01  # a user's closed loop around JSBSim at the rig's 100 Hz
# what the rig's DBC carries to a controller, as JSBSim's properties: three wheel speeds, yaw rate, two
# accelerations, lateral position, heading, ground speed; and what comes back: rudder and both brakes
IO_READS = ("gear/unit[0]/wheel-speed-fps", "gear/unit[1]/wheel-speed-fps", "gear/unit[2]/wheel-speed-fps",
            "velocities/r-rad_sec", "accelerations/udot-ft_sec2", "accelerations/vdot-ft_sec2",
            "position/distance-from-start-lat-mt", "attitude/psi-rad", "velocities/vg-fps")  # fmt: skip
IO_WRITES = ("fcs/rudder-cmd-norm", "fcs/left-brake-cmd-norm", "fcs/right-brake-cmd-norm")
_INPUT_WITH_PORT = re.compile(r"<input\b[^>]*\bport=[^>]*/>|<input\b[^>]*\bport=[^>]*[^/]>.*?</input>", re.DOTALL)


def available() -> str | None:
    """JSBSim's version if the package imports, else None."""
    try:
        import jsbsim
    except ImportError:
        return None
    return getattr(jsbsim, "__version__", "unknown")


@contextlib.contextmanager
def _quiet():
    """JSBSim writes its banner and notes to the C++ streams: send fds 1 and 2 to /dev/null."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)


def aircraft_dir(root: Path, into: Path) -> Path:
    """``into/aircraft/737/737.xml``: the bundled model without its network inputs."""
    text = (root / "aircraft" / MODEL / f"{MODEL}.xml").read_text()
    text = _INPUT_WITH_PORT.sub("", text)
    folder = into / "aircraft" / MODEL
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{MODEL}.xml").write_text(text)
    return into / "aircraft"


def _ready(jsbsim, aircraft: Path):
    """A 737 on the runway at 72 m/s, idle thrust, brakes on, weight on its wheels."""
    jsbsim.FGJSBBase().debug_lvl = 0  # no banner, no notes
    fdm = jsbsim.FGFDMExec(jsbsim.get_default_root_dir())
    fdm.set_debug_level(0)
    fdm.disable_output()
    fdm.set_aircraft_path(str(aircraft))
    if not fdm.load_model(MODEL):
        raise RuntimeError(f"JSBSim could not load its {MODEL}")
    # no set_dt: the model's default rate
    for key, value in (("ic/terrain-elevation-ft", 0.0), ("ic/h-agl-ft", 0.0),  # the trim lifts it onto its gear
                       ("ic/lat-geod-deg", 0.0), ("ic/long-gc-deg", 0.0), ("ic/psi-true-deg", 0.0),  # rolling north
                       ("ic/u-fps", START_SPEED_MPS / FT), ("ic/v-fps", 0.0), ("ic/w-fps", 0.0)):  # fmt: skip
        fdm[key] = value
    if not fdm.run_ic():
        raise RuntimeError("JSBSim: run_ic failed")
    fdm["gear/gear-cmd-norm"] = 1.0  # down
    fdm["propulsion/set-running"] = -1  # every engine running ...
    fdm["fcs/throttle-cmd-norm[0]"] = 0.0  # ... at idle
    fdm["fcs/throttle-cmd-norm[1]"] = 0.0
    fdm.do_trim(GROUND_TRIM)  # settled on the gear: pitch and height for the static load
    fdm["fcs/left-brake-cmd-norm"] = 1.0
    fdm["fcs/right-brake-cmd-norm"] = 1.0
    return fdm


def _state(fdm) -> dict:
    return {"sim_time_s": fdm.get_sim_time(), "speed_mps": fdm["velocities/vg-fps"] * FT,
            "h_agl_m": fdm["position/h-agl-ft"] * FT, "wow": [int(fdm[f"gear/unit[{i}]/WOW"]) for i in range(3)],
            "distance_m": fdm["position/distance-from-start-mag-mt"]}  # fmt: skip


def rollout(io: bool = False) -> dict:
    """One ground roll from 72 m/s to below 1 m/s; wall time of the run loop only. ``io``: every
    ``IO_PERIOD_S`` of simulated time the loop also reads ``IO_READS`` and writes ``IO_WRITES``
    (the same commands it holds: rudder neutral, brakes full), as a user's controller would."""
    import jsbsim

    with tempfile.TemporaryDirectory(prefix="hil-bench-jsbsim-") as tmp, _quiet():
        aircraft = aircraft_dir(Path(jsbsim.get_default_root_dir()), Path(tmp))
        t_setup = time.perf_counter()
        fdm = _ready(jsbsim, aircraft)
        setup_s = time.perf_counter() - t_setup
        start = _state(fdm)
        dt = fdm.get_delta_t()
        max_steps, stop_fps = round(MAX_TIME_S / dt), STOP_SPEED_MPS / FT
        run, get, put, now = fdm.run, fdm.get_property_value, fdm.set_property_value, fdm.get_sim_time
        missing = [p for p in IO_READS + IO_WRITES if not fdm.get_property_manager().hasNode(p)] if io else []
        if missing:
            raise RuntimeError(f"JSBSim's {MODEL} has no {', '.join(missing)}")
        writes = tuple(zip(IO_WRITES, (0.0, 1.0, 1.0), strict=True))
        steps, next_io, exchanges = 0, now(), 0
        t0 = time.perf_counter()
        while steps < max_steps and get("velocities/vg-fps") >= stop_fps:
            if io and now() >= next_io:
                values = [get(p) for p in IO_READS]  # noqa: F841 - what a controller would be given
                for p, v in writes:
                    put(p, v)
                next_io += IO_PERIOD_S
                exchanges += 1
            run()
            steps += 1
        wall = time.perf_counter() - t0
        end = _state(fdm)
        end["idle_thrust_N"] = fdm["propulsion/engine[0]/thrust-lbs"] * 4.4482216152605
        end["n1_pct"] = fdm["propulsion/engine[0]/n1"]
    sim = end["sim_time_s"] - start["sim_time_s"]
    return {"model": MODEL, "dt_s": dt, "steps": steps, "sim_time_s": sim, "wall_s": wall,
            "realtime_factor": sim / wall if wall > 0 else float("inf"), "setup_s": setup_s,
            "io": f"{len(IO_READS)} reads and {len(IO_WRITES)} writes every {IO_PERIOD_S * 1e3:g} ms, {exchanges} times" if io else None,
            "io_exchanges": exchanges,
            "start": start, "end": end}  # fmt: skip


def ground_check() -> dict:
    """The same rollout, untimed, read every step: does it stay on the ground? Whether all three
    gears had weight on their wheels at every step, the height of the reference point above the
    runway (min, max: constant on a loaded gear) and the mean deceleration. Once per bench."""
    import jsbsim

    with tempfile.TemporaryDirectory(prefix="hil-bench-jsbsim-") as tmp, _quiet():
        fdm = _ready(jsbsim, aircraft_dir(Path(jsbsim.get_default_root_dir()), Path(tmp)))
        max_steps, steps = round(MAX_TIME_S / fdm.get_delta_t()), 0
        on_ground, h_lo, h_hi = True, float("inf"), -float("inf")
        while steps < max_steps and fdm["velocities/vg-fps"] * FT >= STOP_SPEED_MPS:
            fdm.run()
            steps += 1
            s = _state(fdm)
            on_ground = on_ground and all(s["wow"])
            h_lo, h_hi = min(h_lo, s["h_agl_m"]), max(h_hi, s["h_agl_m"])
    return {"steps": steps, "wow_every_step": on_ground, "h_agl_min_m": h_lo, "h_agl_max_m": h_hi,
            "final_speed_mps": s["speed_mps"], "distance_m": s["distance_m"], "sim_time_s": s["sim_time_s"],
            "mean_decel_mps2": (START_SPEED_MPS - s["speed_mps"]) / s["sim_time_s"]}  # fmt: skip
