"""A controller in its own process that knows the rig only through dbc/aog.dbc: python-can and
cantools, nothing of this project. Start `hil run --controller external` and this on the same
bus (docs/controllers.md, "An outside controller"):

    python outside_pd.py --dbc dbc/aog.dbc --interface udp_multicast --channel 239.74.163.2
    python outside_pd.py --dbc dbc/aog.dbc --interface socketcan --channel vcan0

The law (``OutsideLaw``) also runs inside the rig as a plugin, ``--controller outside_pd.py:OutsideLaw``,
so the same law can be compared on the bus and in SIL.
"""

from __future__ import annotations

import argparse
import math
import time
from types import SimpleNamespace

SENSORS = ("WHEEL_SPEEDS", "INERTIAL", "RUNWAY_POSITION")
FIELDS = {"NoseWheelSpeed": "nose_wheel_speed_radps", "LeftMainWheelSpeed": "left_wheel_speed_radps",
          "RightMainWheelSpeed": "right_wheel_speed_radps", "YawRate": "yaw_rate_radps",
          "LongitudinalAccel": "longitudinal_accel_mps2", "LateralAccel": "lateral_accel_mps2",
          "LateralPosition": "lateral_position_m", "Heading": "heading_rad", "GroundSpeed": "ground_speed_mps"}
INIT, ACTIVE, FINISHED = 0, 1, 3  # CTRL_STATUS Mode; PLANT_STATUS Phase 1 ROLLING, >= 2 the run is over


class OutsideLaw:
    """PD on lateral position and heading: the rudder, and a brake torque difference on top of a
    fixed symmetric torque. Constants for the A320-class aircraft of the built-in scenarios."""

    name = "outside-pd"
    RUDDER_LIMIT_RAD = math.radians(20.0)  # the rudder's stop (the DBC's RudderAngleCmd allows 30 deg)
    BRAKE_NM = 26000.0  # each main gear, open loop (no slip control): a mean 1.7 m/s^2 on the built-in runs
    BRAKE_MAX_NM = 40000.0

    def __init__(self, ctx=None):
        pass

    def step(self, t_s: float, m) -> SimpleNamespace:
        y, psi, r = m.lateral_position_m, m.heading_rad, m.yaw_rate_radps
        # +y left, +psi nose-left; a positive rudder yaws the nose left, more torque on the right
        # gear yaws it right: push against both
        rudder = -(math.radians(2.0) * y + 2.0 * psi + 1.5 * r)
        rudder = min(max(rudder, -self.RUDDER_LIMIT_RAD), self.RUDDER_LIMIT_RAD)
        diff = -(1500.0 * y + 6.0e4 * psi + 4.0e4 * r)  # right minus left, N m
        left = min(max(self.BRAKE_NM - 0.5 * diff, 0.0), self.BRAKE_MAX_NM)
        right = min(max(self.BRAKE_NM + 0.5 * diff, 0.0), self.BRAKE_MAX_NM)
        return SimpleNamespace(rudder_cmd_rad=rudder, brake_left_Nm=left, brake_right_Nm=right, yaw_moment_cmd_Nm=0.0)


def crc8(data: bytes) -> int:
    """CRC-8 SAE J1850: poly 0x1D, init 0xFF, xorout 0xFF (the DBC's comment)."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


class Wire:
    """The DBC's frames: counter in byte 6, CRC over the data id (0x0A00 + id, low byte first) and bytes 0-6."""

    def __init__(self, db):
        self.db = db
        self.counters: dict[str, int] = {}

    def _e2e(self, msg) -> tuple[str, str, int]:
        counter = next(s.name for s in msg.signals if s.name.endswith("Counter"))
        crc = next(s.name for s in msg.signals if s.name.endswith("Crc"))
        return counter, crc, 0x0A00 + msg.frame_id

    def encode(self, name: str, values: dict, counter: int | None = None):
        import can

        msg = self.db.get_message_by_name(name)
        c_sig, crc_sig, data_id = self._e2e(msg)
        if counter is None:  # a message's own sequence (CTRL_STATUS); commands answer the sensors' counter
            counter = self.counters[name] = (self.counters.get(name, -1) + 1) & 0xF
        data = bytearray(msg.encode({**values, c_sig: counter, crc_sig: 0}))
        data[7] = crc8(bytes([data_id & 0xFF, data_id >> 8]) + bytes(data[:7]))
        return can.Message(arbitration_id=msg.frame_id, data=bytes(data), is_extended_id=False)

    def decode(self, frame):
        """(name, values, counter), or None: an unknown id, a wrong DLC or a bad CRC is dropped."""
        try:
            msg = self.db.get_message_by_frame_id(frame.arbitration_id)
        except KeyError:
            return None
        c_sig, _, data_id = self._e2e(msg)
        data = bytes(frame.data)
        if len(data) != 8 or crc8(bytes([data_id & 0xFF, data_id >> 8]) + data[:7]) != data[7]:
            return None
        values = msg.decode(data, decode_choices=False)
        return msg.name, values, int(values[c_sig])


def run(bus, wire: Wire, law: OutsideLaw, period_s: float = 0.01) -> int:
    going, k, last_counter, periods, sets = False, None, 0, 0, {}
    next_announce = 0.0
    while True:
        if not going and time.monotonic() >= next_announce:  # say we are here, every 100 ms, until the plant says go
            bus.send(wire.encode("CTRL_STATUS", {"Mode": INIT, "FaultFlags": 0, "SolveTimeUs": 0, "YawMomentCmd": 0}))
            next_announce = time.monotonic() + 0.1
        got = wire.decode(frame) if (frame := bus.recv(0.005)) is not None else None
        if got is None:
            continue
        name, values, counter = got
        if name == "PLANT_STATUS" and values["Phase"] >= 2:
            bus.send(wire.encode("CTRL_STATUS", {"Mode": FINISHED, "FaultFlags": 0, "SolveTimeUs": 0, "YawMomentCmd": 0}))
            return periods
        going = going or name in SENSORS or name == "PLANT_STATUS" and values["Phase"] == 1
        if name not in SENSORS:
            continue
        have = sets.setdefault(counter, {})
        have.update(values)
        have[name] = True
        if not all(m in have for m in SENSORS):
            continue
        del sets[counter]
        k = 0 if k is None else k + ((counter - last_counter) % 16 or 16)  # periods since the first
        last_counter = counter
        cmd = law.step(k * period_s, SimpleNamespace(**{field: float(have[sig]) for sig, field in FIELDS.items()}))
        bus.send(wire.encode("RUDDER_CMD", {"RudderAngleCmd": math.degrees(cmd.rudder_cmd_rad)}, counter))
        bus.send(wire.encode("BRAKE_TORQUE_CMD", {"LeftBrakeTorqueCmd": cmd.brake_left_Nm,
                                                  "RightBrakeTorqueCmd": cmd.brake_right_Nm}, counter))
        if periods % 10 == 0:
            bus.send(wire.encode("CTRL_STATUS", {"Mode": ACTIVE, "FaultFlags": 0, "SolveTimeUs": 0, "YawMomentCmd": 0}))
        periods += 1


def main() -> None:
    import can
    import cantools

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dbc", required=True)
    p.add_argument("--interface", default="udp_multicast")
    p.add_argument("--channel", default="239.74.163.2")
    a = p.parse_args()
    with can.Bus(interface=a.interface, channel=a.channel, receive_own_messages=False) as bus:
        periods = run(bus, Wire(cantools.database.load_file(a.dbc)), OutsideLaw())
    print(f"outside-pd: {periods} periods answered")


if __name__ == "__main__":
    main()
