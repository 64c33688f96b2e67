"""A brake ECU written from docs/ecu.md alone: python-can and cantools, nothing of this project.
It receives BRAKE_TORQUE_CMD, WHEEL_SPEEDS and PLANT_STATUS and sends BRAKE_STATUS, with its own
CRC-8 and alive counter. Start it apart from `hil run --brakes external` on the same bus:

    python outside_ecu.py --dbc dbc/aog.dbc --mode realtime
    python outside_ecu.py --dbc dbc/aog.dbc --mode lockstep --interface socketcan --channel vcan0

It ends when PLANT_STATUS says the run is over (Phase >= 2), or on SIGTERM / Ctrl-C, and then
prints one line: the frames it answered.
"""

from __future__ import annotations

import argparse
import signal
import time

ROLLING, STOPPED = 1, 2  # PLANT_STATUS Phase: the plant's "go", and the first of the end phases
NONE, CMD_TIMEOUT = 0, 1  # BRAKE_STATUS Fault
ANNOUNCE_S = 0.1  # lockstep: the start-up announcement's period
STARTUP_LIMIT_S = 300.0  # lockstep: no frame from the plant in this long (--startup-timeout): give up
LOCKSTEP_GONE_CYCLES = 500  # lockstep: this many cycle times without a frame: the rig is gone
MAX_AGE_CYCLES = 3  # a received message older than this is not used
COMMAND_TIMEOUT_S = 0.05  # without a valid command for longer: symmetric braking, CMD_TIMEOUT


def crc8(data: bytes) -> int:
    """CRC-8 SAE J1850: polynomial 0x1D, initial value 0xFF, final XOR 0xFF, MSB first."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


class Wire:
    """The DBC's frames: alive counter in byte 6, CRC in byte 7 over the E2EDataId (low, high) and bytes 0-6."""

    def __init__(self, db):
        self.db = db
        self.last_counter: dict[str, int] = {}

    @staticmethod
    def _parts(msg) -> tuple[str, str, int]:
        counter = next(s.name for s in msg.signals if s.name.endswith("Counter"))
        crc = next(s.name for s in msg.signals if s.name.endswith("Crc"))
        return counter, crc, int(msg.dbc.attributes["E2EDataId"].value)

    def encode(self, name: str, values: dict, counter: int):
        import can

        msg = self.db.get_message_by_name(name)
        c_sig, crc_sig, data_id = self._parts(msg)
        data = bytearray(msg.encode({**values, c_sig: counter & 0xF, crc_sig: 0}))
        data[7] = crc8(bytes([data_id & 0xFF, data_id >> 8]) + bytes(data[:7]))
        return can.Message(arbitration_id=msg.frame_id, data=bytes(data), is_extended_id=False)

    def decode(self, frame, wanted: tuple[str, ...]):
        """(name, values, counter) of a frame of ``wanted`` that passes the checks, else None:
        DLC 8, CRC, and an alive counter that moved on by 1 or 2 (the first frame of a
        message, and a frame after a bigger jump, set the reference)."""
        if frame.is_error_frame or frame.is_extended_id:
            return None
        try:
            msg = self.db.get_message_by_frame_id(frame.arbitration_id)
        except KeyError:
            return None
        if msg.name not in wanted:
            return None
        c_sig, _, data_id = self._parts(msg)
        data = bytes(frame.data)
        if len(data) != 8 or crc8(bytes([data_id & 0xFF, data_id >> 8]) + data[:7]) != data[7]:
            return None
        counter = data[6] & 0xF
        last = self.last_counter.get(msg.name)
        self.last_counter[msg.name] = counter
        if last is not None and (counter - last) % 16 not in (1, 2):
            return None  # repeated, or too far on
        return msg.name, msg.decode(data, decode_choices=False), counter


class EcuModel:
    """docs/ecu.md, "The ECU model": torque tracking through a first-order lag with a rate
    limit, the slip anti-skid, the command time-out. Constants default to the A320 of the
    built-in scenarios (the page's table)."""

    def __init__(self, a):
        self.t_max, self.tau, self.rate = a.max_torque, a.time_constant, a.rate_limit
        self.r_nose, self.r_main = a.nose_radius, a.main_radius
        self.applied = [0.0, 0.0]
        self.scale = [1.0, 1.0]
        self.last_cmd = (0.0, 0.0)
        self.last_cmd_t: float | None = None

    def step(self, t: float, dt: float, cmd, wheels) -> dict:
        fault = NONE
        if cmd is not None:
            self.last_cmd, self.last_cmd_t = cmd, t
            target = cmd
        elif self.last_cmd_t is not None and t - self.last_cmd_t <= COMMAND_TIMEOUT_S:
            target = self.last_cmd
        else:
            mean = 0.5 * (self.last_cmd[0] + self.last_cmd[1])
            target, fault = (mean, mean), CMD_TIMEOUT
        if wheels is not None:
            self._antiskid(dt, wheels)
        active = (self.scale[0] < 1.0, self.scale[1] < 1.0)
        scales = self.scale if fault == NONE else [min(self.scale)] * 2
        n = max(1, round(dt / 0.001))  # 1 ms sub-steps
        h = dt / n
        for i in (0, 1):
            goal = min(max(target[i], 0.0), self.t_max) * scales[i]
            dmax = self.rate * h
            x = self.applied[i]
            for _ in range(n):
                dx = (goal - x) * h / self.tau
                x += dmax if dx > dmax else (-dmax if dx < -dmax else dx)
            self.applied[i] = x
        return {"LeftBrakeTorqueApplied": self.applied[0], "RightBrakeTorqueApplied": self.applied[1],
                "AntiskidActiveLeft": int(active[0]), "AntiskidActiveRight": int(active[1]), "Fault": fault}  # fmt: skip

    def _antiskid(self, dt: float, w) -> None:
        v_ref = w[0] * self.r_nose
        if v_ref < 3.0:
            self.scale = [1.0, 1.0]
            return
        for i, wheel in ((0, w[1]), (1, w[2])):
            slip = 1.0 - wheel * self.r_main / v_ref
            if slip > 0.20:
                self.scale[i] = max(0.0, self.scale[i] - 20.0 * dt)
            elif slip < 0.10:
                self.scale[i] = min(1.0, self.scale[i] + 2.0 * dt)


IDLE = {"LeftBrakeTorqueApplied": 0, "RightBrakeTorqueApplied": 0, "AntiskidActiveLeft": 0, "AntiskidActiveRight": 0,
        "Fault": NONE}  # fmt: skip
WANTED = ("BRAKE_TORQUE_CMD", "WHEEL_SPEEDS", "PLANT_STATUS")


class Ecu:
    def __init__(self, bus, wire: Wire, model: EcuModel, period_s: float, startup_limit_s: float = STARTUP_LIMIT_S):
        self.bus, self.wire, self.model, self.period = bus, wire, model, period_s
        self.startup_limit_s = startup_limit_s
        self.stopping = False
        self.answered = 0
        self.counter = 0  # own sequence (real time, announcements)
        self.latest: dict[str, tuple[float, dict]] = {}  # message -> (time received, values)

    def _send(self, values: dict, counter: int | None = None) -> None:
        if counter is None:
            counter, self.counter = self.counter, (self.counter + 1) & 0xF
        self.bus.send(self.wire.encode("BRAKE_STATUS", values, counter))

    def _fresh(self, name: str, now: float):
        got = self.latest.get(name)
        return got[1] if got is not None and now - got[0] <= MAX_AGE_CYCLES * self.period + 1e-9 else None

    def _wheels(self, now: float):
        w = self._fresh("WHEEL_SPEEDS", now)
        return None if w is None else (w["NoseWheelSpeed"], w["LeftMainWheelSpeed"], w["RightMainWheelSpeed"])

    def lockstep(self) -> int:
        """Answer each BRAKE_TORQUE_CMD with one BRAKE_STATUS for that period, its counter."""
        start = last_frame = time.monotonic()
        next_announce, going, plant_seen, k = start, False, False, 0
        while not self.stopping:
            now = time.monotonic()
            if not going and now >= next_announce:
                self._send(IDLE)
                next_announce = now + ANNOUNCE_S
            if not plant_seen and now - start > self.startup_limit_s:
                return 3
            if plant_seen and now - last_frame > LOCKSTEP_GONE_CYCLES * self.period:
                return 3
            frame = self.bus.recv(0.05)
            got = self.wire.decode(frame, WANTED) if frame is not None else None
            if got is None:
                continue
            name, values, counter = got
            last_frame, plant_seen = time.monotonic(), plant_seen or name != "BRAKE_TORQUE_CMD"
            sim_t = k * self.period  # simulated time: the periods answered so far
            self.latest[name] = (sim_t, values)
            going = going or name == "BRAKE_TORQUE_CMD" or (name == "PLANT_STATUS" and values["Phase"] >= ROLLING)
            if name == "PLANT_STATUS" and values["Phase"] >= STOPPED:
                return 0
            if name == "BRAKE_TORQUE_CMD":
                cmd = (values["LeftBrakeTorqueCmd"], values["RightBrakeTorqueCmd"])
                self._send(self.model.step(sim_t, self.period, cmd, self._wheels(sim_t)), counter)
                self.answered += 1
                k += 1
        return 0

    def realtime(self) -> int:
        """Every 10 ms from power-on, with the latest fresh command and wheel speeds; as a real
        ECU it waits for the rig however long that takes (SIGTERM ends it)."""
        next_tick = time.monotonic() + self.period
        while not self.stopping:
            now = time.monotonic()
            if now >= next_tick:
                next_tick += self.period  # a late tick is caught up, not skipped
                cmd = self._fresh("BRAKE_TORQUE_CMD", now)
                cmd = None if cmd is None else (cmd["LeftBrakeTorqueCmd"], cmd["RightBrakeTorqueCmd"])
                self._send(self.model.step(now, self.period, cmd, self._wheels(now)))
                self.answered += 1
                continue
            frame = self.bus.recv(max(0.0, min(0.002, next_tick - now)))
            got = self.wire.decode(frame, WANTED) if frame is not None else None
            if got is None:
                continue
            name, values, _ = got
            self.latest[name] = (time.monotonic(), values)
            if name == "PLANT_STATUS" and values["Phase"] >= STOPPED:
                return 0
        return 0


def main() -> int:
    import can
    import cantools

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dbc", required=True)
    p.add_argument("--interface", default="udp_multicast")
    p.add_argument("--channel", default="239.74.163.2")
    p.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime")
    p.add_argument("--startup-timeout", type=float, default=STARTUP_LIMIT_S, help="lockstep: s to wait for the plant")
    # the A320 of the built-in scenarios (docs/ecu.md): another aircraft, other numbers
    p.add_argument("--max-torque", type=float, default=90000.0, help="N m per main gear")
    p.add_argument("--time-constant", type=float, default=0.06, help="s")
    p.add_argument("--rate-limit", type=float, default=300000.0, help="N m/s")
    p.add_argument("--nose-radius", type=float, default=0.37, help="m")
    p.add_argument("--main-radius", type=float, default=0.56, help="m")
    a = p.parse_args()
    db = cantools.database.load_file(a.dbc)
    period = db.get_message_by_name("BRAKE_STATUS").cycle_time / 1000.0
    with can.Bus(interface=a.interface, channel=a.channel, receive_own_messages=False) as bus:
        ecu = Ecu(bus, Wire(db), EcuModel(a), period, a.startup_timeout)

        def stop(signum, frame):
            ecu.stopping = True

        signal.signal(signal.SIGTERM, stop)
        signal.signal(signal.SIGINT, stop)
        print("READY", flush=True)  # the bus is open: frames sent from now on reach us
        code = ecu.lockstep() if a.mode == "lockstep" else ecu.realtime()
    print(f"outside-ecu: {ecu.answered} frames answered ({a.mode}{', gave up: no rig' if code else ''})", flush=True)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
