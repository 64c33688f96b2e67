"""What ``hil bench`` measures, one function a figure; ``hil.bench.report`` repeats and tables them.

Every function here runs one measurement and returns plain numbers: the command interleaves
them repeat by repeat, so figures compared as a ratio meet the same load on a shared machine.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from distributed.diagnostics.plugin import SchedulerPlugin

from hil.config.scenario import Scenario
from hil.errors import HilError
from plant.aircraft import AircraftPlant
from plant.records import PlantInputs

DEG = 0.017453292519943295
CODEC_FRAMES = 500  # per message and operation: about 10 ms of encoding each


# -- SIL ----------------------------------------------------------------------------------


def warm_up(scenario: Scenario, names) -> None:
    """One short closed loop per controller (1 s simulated), untimed: imports, one-time set-up
    and any compilation land here, not in the first timed run."""
    from hil.sil.loop import run_sil

    short = dataclasses.replace(scenario, max_time_s=1.0)
    for name in names:
        run_sil(short, name)


def sil_once(scenario: Scenario, name: str) -> dict:
    """One plain closed loop, then the same loop recording everything (the controller's
    diagnostics each step, then the file), back to back so both meet the same machine load."""
    from hil.recording.runs import write_sil
    from hil.sil.loop import run_sil

    res = run_sil(scenario, name)
    with tempfile.TemporaryDirectory(prefix="hil-bench-") as tmp:
        rec = run_sil(scenario, name, diagnostics=True)
        t1 = time.perf_counter()
        write_sil(rec, Path(tmp))
        t2 = time.perf_counter()
    # loops against loops (each run's own wall_time_s, set-up left out of both: loading the
    # DBC alone is a third of a none loop), then the file on top
    sim, loop = rec.metrics["sim_time_s"], rec.metrics["wall_time_s"]
    return {
        "rtf": res.metrics["realtime_factor"],
        "rtf_loop": sim / loop,
        "rtf_recorded": sim / (loop + t2 - t1),
        "file_ms": (t2 - t1) * 1e3,
        "solve_p50_us": res.metrics["solve_time_p50_us"],
        "solve_p99_us": res.metrics["solve_time_p99_us"],
        "plant_us": plant_step_cost_us(scenario, res.series),
        "sim_time_s": res.metrics["sim_time_s"],
        "end_reason": res.end_reason,
    }


def plant_step_cost_us(scenario: Scenario, series) -> float:
    """Wall time per physics step of the plant alone, replaying the run's commands."""
    cfg = scenario.plant
    steps = round(scenario.control_period_s / cfg.physics_dt_s)
    plant = AircraftPlant(cfg, steps_per_call=steps)
    cmds = list(zip(series["rudder_cmd_deg"], series["brake_cmd_left_Nm"], series["brake_cmd_right_Nm"], strict=True))[:-1]
    inputs = [PlantInputs(rudder_cmd_rad=r * DEG, brake_cmd_left_Nm=bl, brake_cmd_right_Nm=brr) for r, bl, brr in cmds]
    t0 = time.perf_counter()
    t = 0.0
    for u in inputs:
        t = plant.step(t, u).t_s
    return (time.perf_counter() - t0) / max(len(inputs) * steps, 1) * 1e6


def floor_once(scenario: Scenario, name: str) -> dict:
    """The floor of one control period, in microseconds, beside which ``sil_once``'s loop is
    judged: the controller's numerical core (a lateral controller's ``law``: for ``mpc`` the QP's
    build and OSQP's solve; a controller without one, its ``step``), timed around each call in
    a run of its own; the plant's physics steps of a period, replayed alone on that run's
    commands; and the wire (the DBC's saturation and quantisation of the period's sensor and
    command frames), replayed alone on that run's values."""
    from hil.bus.codec import RigCodec
    from hil.bus.signals import WireQuantiser
    from hil.plugins import resolve
    from hil.sil.loop import run_sil

    cls = resolve(name).cls
    clock = time.perf_counter
    core_s, exchanged = [], []
    core = "law" if callable(getattr(cls, "law", None)) else "step"

    class Timed(cls):  # the same controller, its core timed where the loop calls it
        def step(self, t_s, meas):
            if core == "step":
                t0 = clock()
                cmd = super().step(t_s, meas)
                core_s.append(clock() - t0)
            else:
                cmd = super().step(t_s, meas)
            exchanged.append((dataclasses.replace(meas), dataclasses.replace(cmd)))
            return cmd

        if core == "law":
            def law(self, x, vx_mps, est):
                t0 = clock()
                out = super().law(x, vx_mps, est)
                core_s.append(clock() - t0)
                return out

    Timed.__name__ = Timed.__qualname__ = cls.__name__
    res = run_sil(scenario, Timed)
    quantiser = WireQuantiser(RigCodec())
    t0 = clock()
    for sen, cmd in exchanged:  # the measurements are sensor records (plant.records.Sensors): the wire's input as they are
        quantiser.measure(sen)
        quantiser.actuate(cmd)
    wire_us = (clock() - t0) / max(len(exchanged), 1) * 1e6
    steps = round(scenario.control_period_s / scenario.plant.physics_dt_s)
    plant_us = plant_step_cost_us(scenario, res.series) * steps
    core_us = sum(core_s) / max(len(exchanged), 1) * 1e6  # per period (a law not called in a period costs nothing there)
    return {"core": core, "core_us": core_us, "plant_us": plant_us, "wire_us": wire_us, "floor_us": core_us + plant_us + wire_us}


# -- codec --------------------------------------------------------------------------------


def sample_values(codec, name: str) -> dict:
    """A value for every signal of ``name``, a third of the way into its range (an enum's
    second entry), quantised: as a node would send it, and exactly what decode gives back."""
    msg = codec.db.get_message_by_name(name)
    values = {}
    for sname in codec.signal_names(name):
        sig = msg.get_signal_by_name(sname)
        if sig.choices:
            keys = sorted(int(k) for k in sig.choices)
            values[sname] = keys[min(1, len(keys) - 1)]
        else:
            lo = sig.minimum if sig.minimum is not None else 0.0
            hi = sig.maximum if sig.maximum is not None else lo
            values[sname] = lo + (hi - lo) / 3.0
    return codec.quantise(name, values)


def codec_costs(codec, frames: int = CODEC_FRAMES) -> dict:
    """Microseconds per frame of ``encode``, ``decode`` and ``quantise`` (the SIL's stand-in
    for both), ``frames`` times each per message: per message, and the mean over the rig's
    messages (each message's frame once, as the bus mixes them)."""
    per = {}
    for name in codec.message_names():
        values = sample_values(codec, name)
        frame = codec.encode(name, values, 5)
        if codec.decode(frame).reason is not None:  # the sample must be a good frame
            raise HilError(f"bench: {name}: the sample frame does not decode ({codec.decode(frame).reason})")
        enc, dec, qua = codec.encode, codec.decode, codec.quantise
        t0 = time.perf_counter()
        for k in range(frames):
            enc(name, values, k)
        t1 = time.perf_counter()
        for _ in range(frames):
            dec(frame)
        t2 = time.perf_counter()
        for _ in range(frames):
            qua(name, values)
        t3 = time.perf_counter()
        per[name] = {"encode_us": (t1 - t0) / frames * 1e6, "decode_us": (t2 - t1) / frames * 1e6,
                     "quantise_us": (t3 - t2) / frames * 1e6}  # fmt: skip
    mean = {k: sum(p[k] for p in per.values()) / len(per) for k in ("encode_us", "decode_us", "quantise_us")}
    return {**mean, "messages": per}


# -- JSBSim -------------------------------------------------------------------------------


def jsbsim_once(rollouts: int = 5, io: bool = False) -> dict:
    """``rollouts`` ground rolls of JSBSim's 737 (each about 10 ms of wall time here, too short
    alone to time well): their summed simulated time over their summed loop time. ``io``: with
    the reads and writes a user's own 100 Hz closed loop would make (``jsbsim.IO_READS``)."""
    from hil.bench.jsbsim import rollout

    runs = [rollout(io=io) for _ in range(rollouts)]
    sim = sum(r["sim_time_s"] for r in runs)
    wall = sum(r["wall_s"] for r in runs)
    return {**runs[-1], "rollouts": rollouts, "wall_s": wall, "realtime_factor": sim / wall}


# -- the rig in real time -----------------------------------------------------------------

# the messages sent every period; PLANT_STATUS and CTRL_STATUS (100 ms) say little of jitter
PERIOD_MESSAGES = ("WHEEL_SPEEDS", "INERTIAL", "RUNWAY_POSITION", "RUDDER_CMD", "BRAKE_TORQUE_CMD", "BRAKE_STATUS")


def rig_once(scenario_arg: str, duration_s: float, out: Path, *, controller: str = "mpc", live: bool = False) -> dict:
    """One ``hil run --mode realtime`` (brake ECU, the default bus) of ``duration_s`` simulated
    seconds; the figures from its timing.json and nodes/plant.json. ``live``: with ``--live``
    and a headless rerun viewer taking the stream from the start (``_watch``)."""
    cmd = [sys.executable, "-m", "hil.cli", "run", "--scenario", scenario_arg, "--controller", controller,
           "--mode", "realtime", "--duration", f"{duration_s:g}", "--out", str(out)]  # fmt: skip
    t0 = time.perf_counter()
    if live:
        returncode, stderr = _watch(cmd, out)
    else:
        p = subprocess.run(cmd, check=False, capture_output=True, text=True)
        returncode, stderr = p.returncode, p.stderr
    wall = time.perf_counter() - t0
    if returncode != 0:
        raise HilError(f"bench: hil run failed ({returncode}): {(stderr.strip().splitlines() or [''])[-1]}")
    t = json.loads((out / "timing.json").read_text())
    plant = json.loads((out / "nodes" / "plant.json").read_text())
    msgs = t["per_message"]
    jitter = {n: msgs[n]["period_jitter"] for n in PERIOD_MESSAGES if "period_jitter" in msgs.get(n, {})}
    rates = {n: e.get("rate_vs_dbc") for n, e in msgs.items() if n != "PLANT_STATUS"}
    lat = t["sensor_to_command_latency"]
    worst = max(jitter, key=lambda n: jitter[n]["p99_ms"]) if jitter else None
    return {
        "bus": t.get("bus"),
        "wall_s": wall,
        "deadline_misses": t["plant_deadline_misses"],
        "worst_rate_error_pct": max(abs(r - 1.0) * 100 for r in rates.values() if r),
        "jitter_p50_ms": jitter["WHEEL_SPEEDS"]["p50_ms"] if "WHEEL_SPEEDS" in jitter else None,
        "jitter_p99_ms": jitter["WHEEL_SPEEDS"]["p99_ms"] if "WHEEL_SPEEDS" in jitter else None,
        "jitter_worst_p99_ms": jitter[worst]["p99_ms"] if worst else None,
        "jitter_worst_message": worst,
        "latency_p50_ms": lat["p50_ms"], "latency_p99_ms": lat["p99_ms"], "latency_max_ms": lat["max_ms"],
        "wake_late_p99_9_us": plant["step_timing"]["wake_late_us"]["p99.9"],
        "step_work_p99_9_us": plant["step_timing"]["work_us"]["p99.9"],
        "ctrl_solve_p99_us": t["controller"]["solve_time_p99_us"],
        "period_jitter": jitter,
    }  # fmt: skip


def _watch(cmd: list[str], out: Path) -> tuple[int, str]:
    """``cmd --live PORT`` with rerun's viewer (headless, saving beside the run folder) connected
    as soon as the run says where; the run's exit status and stderr."""
    from hil.recording.live import free_port, saving_viewer

    port = free_port()
    run = subprocess.Popen([*cmd, "--live", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines, viewer = [], None
    try:
        for line in run.stderr:
            lines.append(line)
            if viewer is None and "live view on" in line:
                viewer = saving_viewer(f"rerun+http://127.0.0.1:{port}/proxy", out.with_name(out.name + "-live.rrd"))
        run.wait()
    finally:
        for p in (run, viewer):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    return run.returncode, "".join(lines)


# -- campaign throughput ------------------------------------------------------------------

CAMPAIGN_CONTROLLERS = ("none", "lqr")


def campaign_toml(base: str, cases: int) -> str:
    """A fixed campaign of ``cases`` closed loops: ``none`` and ``lqr`` over ``cases / 2``
    values of the wet side's adhesion, 0.10 to 0.35 (the fast and the slow end of the SIL)."""
    n = max(1, cases // len(CAMPAIGN_CONTROLLERS))
    mus = [round(0.10 + 0.25 * i / max(n - 1, 1), 4) for i in range(n)]
    return (f"name = \"bench\"\nbase = {json.dumps(base)}\ncontrollers = {json.dumps(list(CAMPAIGN_CONTROLLERS))}\n"
            f"[grid]\n\"surface.mu_right\" = {json.dumps(mus)}\n")  # fmt: skip


def _warm_worker(scenario: Scenario) -> None:
    """On each worker, before timing: the imports and the one-time set-up a first case pays."""
    from hil.campaigns import grid  # noqa: F401 - what run_case imports
    from hil.sil.loop import run_sil

    short = dataclasses.replace(scenario, max_time_s=0.2)
    for name in CAMPAIGN_CONTROLLERS:
        run_sil(short, name)


class TaskSpan(SchedulerPlugin):
    """A scheduler plugin (the LocalCluster's scheduler runs in this process): the time from
    the first task handed to a worker to the last result back. Only the campaign's cases run
    on the bench's clusters, so that span is the cases' execution, without the client's
    connection, the campaign folder's files or the shutdown."""

    name = "hil-bench-task-span"

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.first, self.last, self.done = None, None, 0

    def transition(self, key, start, finish, *args, **kwargs) -> None:
        now = time.perf_counter()
        if finish == "processing" and self.first is None:
            self.first = now
        elif finish == "memory":
            self.last, self.done = now, self.done + 1

    @property
    def span_s(self) -> float | None:
        return None if self.first is None or self.last is None else self.last - self.first


class Clusters:
    """One LocalCluster per worker count, started once (timed) and kept for every repeat, so a
    repeat times only the campaign; set up as ``--dask local:N`` sets up its cluster
    (processes, one thread each, loopback only, no dashboard)."""

    def __init__(self, workers: tuple[int, ...], scenario: Scenario):
        from distributed import Client, LocalCluster

        self.clusters, self.spans, self.startup_s = {}, {}, {}
        for n in workers:
            t0 = time.perf_counter()
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})  # fmt: skip
            with Client(cluster) as client:
                client.wait_for_workers(n)
                client.run(_warm_worker, scenario)
            self.spans[n] = TaskSpan()
            cluster.scheduler.add_plugin(self.spans[n])
            self.clusters[n] = cluster
            self.startup_s[n] = time.perf_counter() - t0

    def address(self, n: int) -> str:
        return self.clusters[n].scheduler_address

    def close(self) -> None:
        # last opened, first closed: each LocalCluster quietens dask's loggers while it lives
        # and restores the levels it found when it closes
        for cluster in reversed(list(self.clusters.values())):
            cluster.close()


def busy(n: int) -> int:
    """Pure-Python arithmetic, nothing shared: what two processes of it gain from two CPUs."""
    s = 0
    for i in range(n):
        s += i * i
    return s


def cpu_parallel_speedup(pool, n: int = 2_000_000, samples: int = 3) -> float:
    """How much of a second CPU this machine gives right now (a shared guest's two vCPUs are
    not always two CPUs): two ``busy`` calls one after the other over the same two at once, in
    a pool of two processes; the median of ``samples`` such pairs, about 0.2 s each."""
    ratios = []
    for _ in range(samples):
        t0 = time.perf_counter()
        pool.apply(busy, (n,))
        pool.apply(busy, (n,))
        t1 = time.perf_counter()
        pool.map(busy, [n, n], chunksize=1)
        t2 = time.perf_counter()
        ratios.append((t1 - t0) / (t2 - t1))
    return sorted(ratios)[len(ratios) // 2]


def campaign_once(campaign, clusters: Clusters, n: int) -> dict:
    """The whole campaign through ``run_campaign`` on cluster ``n``, into a fresh folder (nothing
    reused). ``cases_per_min`` counts the cases' execution (``TaskSpan``); ``end_to_end`` the
    whole call (connecting a client, writing each case's file, closing)."""
    from hil.campaigns.grid import run_campaign

    span = clusters.spans[n]
    span.reset()
    with tempfile.TemporaryDirectory(prefix="hil-bench-sweep-") as tmp:
        t0 = time.perf_counter()
        report = run_campaign(campaign, Path(tmp) / "out", dask=clusters.address(n), quiet=True)
        wall = time.perf_counter() - t0
    if report.errors:
        raise HilError(f"bench: {report.errors} of the campaign's {report.total} cases failed")
    if span.done != report.ran or not span.span_s:
        raise HilError(f"bench: the scheduler saw {span.done} tasks finish for the campaign's {report.ran} cases")
    return {"cases": report.ran, "execution_s": span.span_s, "cases_per_min": report.ran / (span.span_s / 60.0),
            "wall_s": wall, "end_to_end_cases_per_min": report.ran / (wall / 60.0)}  # fmt: skip
