"""Independent peers on vcan0 for the real-kernel tier: can-utils (``candump``, ``cansend``,
``canplayer``) as processes, ``hil run`` / ``hil record`` as a user starts them, and an
E2E check written from the interface control document alone.

Everything here is a real process or a real socket on the kernel's vcan0; nothing is faked.
"""

from __future__ import annotations

import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import can
import cantools
import pytest

from hil.bus.dbc import DEFAULT_DBC
from hil.bus.transport import BusSpec, id_filters, open_bus
from tests.bus.crc_reference import crc8_j1850_bitwise

CHANNEL = "vcan0"
SPEC = BusSpec("socketcan", CHANNEL)
BUS = f"socketcan:{CHANNEL}"
SCENARIO = "paper-0.9-0.3"
# Simulated seconds per run: Python in the VM is ~30 times slower than on the host and a run's
# start-up (imports) costs about a minute there, so runs are short and each carries many checks.
DURATION_S = 1.5
PYTHONCAN_OPTIONS = ("-i", "socketcan", "-c", CHANNEL, "-b", "500000")  # vcan0 opened by python-can's own bus options
DIAG_IDS = (0x7A0, 0x7A8, 0x7DF)  # dbc/aog_diag.toml's ISO-TP ids: the tester's and the ECU's frames after the run, not the ICD's
# wall time one `hil run` may take in the VM (measured: about 330 s once the nodes took their
# first step ahead of the barrier, about 190 s since their imports were cut)
RUN_TIMEOUT_S = 900
# Every run in the VM: no plot.png (matplotlib's import and drawing take about a minute of the
# guest's CPU; the plot is the same code on every bus and the main suite draws it), and a node's
# loop may stand still longer than on a host before it counts as silent (hil.nodes.launcher's
# SILENT_S: under the emulated CPU, with the tier's two halves at once, a loop once stalled 3 s).
VM_RUN_ARGS = ("--no-plot", "--silent-after", "30")
MARK_ID = 0x7FE  # not in the DBC: the marker that tells a capture has started
MARK = can.Message(arbitration_id=MARK_ID, data=b"hil-mark", is_extended_id=False)
ERROR_FRAME = "20000080#0000000000000000"  # CAN_ERR_FLAG | CAN_ERR_BUSERROR, as a CAN controller reports one


def key(msg: can.Message) -> tuple:
    """What two recordings of one frame must agree on: id, id kind, error flag, data. Of an
    error frame, only that it is one, where it is: each log format keeps a different part of it
    (candump's log its class and bytes, ASC neither)."""
    if msg.is_error_frame:
        return ("error", False, True, b"")
    return (msg.arbitration_id, msg.is_extended_id, msg.is_error_frame, bytes(msg.data))


def cansend(frame: str) -> None:
    """One frame through can-utils' ``cansend`` (its own socket, its own process)."""
    p = subprocess.run(["cansend", CHANNEL, frame], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, f"cansend {CHANNEL} {frame}: exit {p.returncode}: {p.stderr}"


class Candump:
    """``candump -L vcan0`` (error frames too) writing to a file, as a context manager.

    On entry it sends marker frames until candump has written one, so the capture is known to
    be listening; ``frames()`` are the frames after the last marker. On exit it waits until
    the file stops growing (the kernel has handed over everything), then stops candump."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> "Candump":
        self._out = open(self.path, "w")
        # ",0:0,#FFFFFFFF": every data frame and every error class (candump takes no error frames unasked)
        self.proc = subprocess.Popen(["candump", "-L", f"{CHANNEL},0:0,#FFFFFFFF"], stdout=self._out, stderr=subprocess.PIPE)
        deadline = time.monotonic() + 60
        with open_bus(SPEC) as bus:
            while f"{MARK_ID:03X}#" not in self.path.read_text():
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    self.stop()
                    pytest.fail(f"candump never wrote the marker frame: exit {self.proc.returncode}")
                bus.send(MARK)
                time.sleep(0.2)
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def stop(self) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        size, quiet_since = -1, time.monotonic()
        while time.monotonic() - quiet_since < 1.0:
            now = self.path.stat().st_size
            if now != size:
                size, quiet_since = now, time.monotonic()
            time.sleep(0.1)
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._out.close()

    def frames(self) -> list[can.Message]:
        lines = self.path.read_text().splitlines()
        marks = [i for i, line in enumerate(lines) if f" {MARK_ID:03X}#" in line]
        body = "\n".join(lines[marks[-1] + 1:] if marks else lines) + "\n"
        tail = self.path.with_suffix(".after-mark.log")
        tail.write_text(body)
        with can.LogReader(str(tail)) as reader:
            return list(reader)


def read_log(path: Path) -> list[can.Message]:
    with can.LogReader(str(path)) as reader:
        return list(reader)


def hil_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "hil.cli", *args]


def run_cmd(out: Path, *args: str) -> list[str]:
    return hil_cmd("run", "--bus", BUS, "--scenario", SCENARIO, "--duration", str(DURATION_S), "--out", str(out), *VM_RUN_ARGS, *args)


def finish_run(proc: subprocess.Popen, out: Path) -> str:
    """Wait for a `hil run` started with ``run_cmd``; its stdout, or a failure showing why."""
    try:
        stdout, stderr = proc.communicate(timeout=RUN_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        stdout, stderr = proc.communicate()
        pytest.fail(f"hil run did not end within {RUN_TIMEOUT_S} s:\n{stdout}\n{stderr}\n{node_logs(out)}")
    if proc.returncode != 0:
        pytest.fail(f"hil run failed ({proc.returncode}):\n{stdout}\n{stderr}\n{node_logs(out)}")
    return stdout


def node_logs(out: Path) -> str:
    return "\n".join(f"--- {f.name}\n{f.read_text()[-2000:]}" for f in sorted(Path(out).glob("logs/*.log")))


class HilRecord:
    """``hil record --bus socketcan:vcan0 --out PATH`` (or the bus given by ``bus_args``, such as
    python-can's own options, ``PYTHONCAN_OPTIONS``) as a process, waited for until READY; it
    stops by itself at the end of the run (PLANT_STATUS Phase >= 2)."""

    def __init__(self, path: Path, bus_args: tuple[str, ...] = ("--bus", BUS)):
        self.path = Path(path)
        self.err = self.path.with_suffix(self.path.suffix + ".stderr")
        self.proc = subprocess.Popen(hil_cmd("record", *bus_args, "--out", str(self.path)), stdout=subprocess.PIPE,
                                     stderr=open(self.err, "w"), text=True)  # fmt: skip

    def wait_ready(self, timeout_s: float = 300) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if select.select([self.proc.stdout], [], [], 1.0)[0]:
                line = self.proc.stdout.readline()
                if line.strip() == "READY":
                    return
                if not line:
                    break
        self.proc.kill()
        pytest.fail(f"hil record {self.path.name} not READY within {timeout_s} s: {self.err.read_text()[-1500:]}")

    def wait(self, timeout_s: float = 120) -> None:
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            pytest.fail(f"hil record {self.path.name} did not stop at the end of the run")
        assert self.proc.returncode == 0, f"hil record {self.path.name}: exit {self.proc.returncode}: {self.err.read_text()[-1500:]}"

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


# ---------------------------------------------------------------------- the ICD's E2E, from the DBC alone
@dataclass(frozen=True)
class E2EFields:
    name: str
    data_id: int
    counter: str
    crc: str


def e2e_fields(db: cantools.database.Database) -> dict[int, E2EFields]:
    out = {}
    for m in db.messages:
        counter = [s.name for s in m.signals if s.name.endswith("Counter")]
        crc = [s.name for s in m.signals if s.name.endswith("Crc")]
        assert len(counter) == 1 and len(crc) == 1, f"{m.name}: counter {counter}, crc {crc}"
        out[m.frame_id] = E2EFields(m.name, int(m.dbc.attributes["E2EDataId"].value), counter[0], crc[0])
    return out


def load_dbc() -> cantools.database.Database:
    return cantools.database.load_file(str(DEFAULT_DBC))


def check_e2e(db: cantools.database.Database, frames: list[can.Message]) -> dict[str, list[int]]:
    """Decode every frame with cantools and check its CRC (CRC-8 SAE J1850 over the data id,
    low byte first, then bytes 0-6, against byte 7's Crc signal). Returns each message's
    counters in order; raises AssertionError naming the first bad frame."""
    fields = e2e_fields(db)
    counters: dict[str, list[int]] = {}
    for i, msg in enumerate(frames):
        assert not msg.is_error_frame and not msg.is_extended_id and msg.arbitration_id in fields, f"frame {i}: {msg}"
        f = fields[msg.arbitration_id]
        assert msg.dlc == 8, f"frame {i} {f.name}: DLC {msg.dlc}"
        values = db.decode_message(msg.arbitration_id, bytes(msg.data), decode_choices=False, scaling=False)
        body = bytes(msg.data[:7])
        want = crc8_j1850_bitwise(bytes([f.data_id & 0xFF, f.data_id >> 8]) + body)
        assert values[f.crc] == want == msg.data[7], f"frame {i} {f.name} {bytes(msg.data).hex()}: CRC {values[f.crc]:#04x}, expected {want:#04x}"
        counters.setdefault(f.name, []).append(int(values[f.counter]))
    return counters


def counter_breaks(seq: list[int]) -> list[tuple[int, int, int]]:
    """(index, previous, this) wherever an alive counter did not advance by exactly 1 mod 16."""
    return [(i, seq[i - 1], seq[i]) for i in range(1, len(seq)) if seq[i] != (seq[i - 1] + 1) % 16]


def frame_text(frame_id: int, data: bytes) -> str:
    """cansend's notation: 3 hex digits for a standard id, 8 for extended and error frames."""
    return f"{frame_id:03X}#{data.hex().upper()}"


def with_good_crc(fields: E2EFields, body7: bytes) -> bytes:
    return body7 + bytes([crc8_j1850_bitwise(bytes([fields.data_id & 0xFF, fields.data_id >> 8]) + body7)])


@dataclass
class InjectedRun:
    out: Path
    stdout: str
    capture: list[can.Message]
    injected: list[str]  # cansend notation, in the order sent
    sensors_before: int  # WHEEL_SPEEDS frames seen before the first injection
    sensor_after: bool  # a WHEEL_SPEEDS frame came after the last injection: the run was still going
    recordings: tuple[Path, ...] = ()  # `hil record`s of the run, listening before its first frame


def run_with_injections(out: Path, capture_path: Path, run_args: tuple[str, ...], frames: list[str], *,
                        record_to: tuple[Path, ...] = (), after_sensors: int = 40, record_bus: dict | None = None) -> InjectedRun:  # fmt: skip
    """`hil run` on vcan0 with candump (and a `hil record` per ``record_to``, on the bus arguments
    ``record_bus`` gives it, ``--bus socketcan:vcan0`` by default) listening from
    before its first frame; once ``after_sensors`` WHEEL_SPEEDS frames have passed (the run has
    started and every node's supervision is fresh), ``frames`` go out through cansend, one
    process each, while the run goes on.

    Not earlier than period 40 or so: in the VM a controller step takes 0.1-0.4 s in the first
    periods (against 36 ms later), each cansend process costs 0.2-0.5 s of the guest's two
    CPUs, and a lockstep peer silent for 1 s (100 cycles) ends the run; injected at period 3,
    both runs of one session aborted that way on a loaded host."""
    recorders: list[HilRecord] = []
    try:
        with Candump(capture_path) as capture, open_bus(SPEC, can_filters=id_filters([0x110])) as watch:
            recorders = [HilRecord(path, *([record_bus[path]] if path in (record_bus or {}) else [])) for path in record_to]
            for r in recorders:
                r.wait_ready()
            proc = subprocess.Popen(run_cmd(out, *run_args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            try:
                seen, deadline = 0, time.monotonic() + RUN_TIMEOUT_S
                while seen < after_sensors and time.monotonic() < deadline and proc.poll() is None:
                    seen += watch.recv(1.0) is not None
                for frame in frames:
                    cansend(frame)
                sent_at = time.time()
                after = False
                while not after and proc.poll() is None:
                    msg = watch.recv(1.0)
                    # kernel receive stamps: frames queued before the injections do not count
                    after = msg is not None and msg.timestamp > sent_at
            finally:
                stdout = finish_run(proc, out)
            for r in recorders:
                r.wait()
    finally:
        for r in recorders:
            r.kill()
    return InjectedRun(out, stdout, capture.frames(), frames, seen, after, tuple(record_to))


def fault_frames(db: cantools.database.Database, *, repeated: bool = False) -> dict[str, str]:
    """Frames for cansend, one per fault, by name; each one a node must reject or ignore.
    ``repeated`` adds a BRAKE_STATUS pair (the first frame taken, the same again a repeated
    counter): only where nobody else sends BRAKE_STATUS, and not in a run compared with SIL,
    since a controller that saw a valid BRAKE_STATUS and then lost it stops differential
    braking (BRAKE_STATUS_LOST), as it should."""
    fields = {f.name: f for f in e2e_fields(db).values()}

    def good(name: str, counter: int) -> bytes:
        # every signal zero (in range for each message of this DBC) but the alive counter
        return with_good_crc(fields[name], bytes(6) + bytes([counter]))

    def bad_crc(name: str, counter: int) -> bytes:
        g = good(name, counter)
        return g[:7] + bytes([g[7] ^ 0x5A])

    fid = {name: db.get_message_by_name(name).frame_id for name in fields}
    out = {
        "crc": frame_text(fid["WHEEL_SPEEDS"], bad_crc("WHEEL_SPEEDS", 5)),
        "dlc": frame_text(fid["INERTIAL"], bytes([1, 2])),
        "unknown": frame_text(0x555, bytes.fromhex("DEADBEEF")),
        "foreign": frame_text(fid["RUDDER_CMD"], bad_crc("RUDDER_CMD", 7)),  # on the controller's own id
    }
    if repeated:
        out["first"] = out["repeated"] = frame_text(fid["BRAKE_STATUS"], good("BRAKE_STATUS", 3))
    return out


def injected_keys(run: InjectedRun) -> list[tuple]:
    """``key``s of the injected data frames (not error frames), in the order sent."""
    out = []
    for text in run.injected:
        fid, data = text.split("#")
        if len(fid) == 3:
            out.append((int(fid, 16), False, False, bytes.fromhex(data)))
    return out


def without_injected(run: InjectedRun) -> list[can.Message]:
    """The capture minus one copy of each injected frame, each of which must be in it."""
    rest = list(run.capture)
    for k in injected_keys(run):
        i = next((i for i, m in enumerate(rest) if key(m) == k), None)
        assert i is not None, f"injected frame {k} is not in candump's capture"
        del rest[i]
    return rest


def ignored_by(db: cantools.database.Database, node: str) -> list[str]:
    """The DBC's messages ``node`` neither sends nor receives: what its kernel filter drops."""
    return [m.name for m in db.messages if node not in m.senders and node not in m.receivers]
