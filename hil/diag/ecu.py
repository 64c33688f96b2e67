"""The emulated brake ECU's diagnostics, as its node runs them: the monitors that set its DTCs,
its DTC memory, its UDS server and the ISO-TP link on the run's bus.

The monitors run every period the ECU steps, on what it sees (``monitor``):

- C1012 brake commands lost: the ECU's command time-out (BRAKE_STATUS.Fault CMD_TIMEOUT, or under
  HYDRAULIC), once a valid command has come this cycle (before the first one nothing was lost);
- C1013 brake command invalid: BRAKE_TORQUE_CMD frames rejected since the last period (CRC,
  counter, a value out of range);
- C1014 hydraulic fault: BRAKE_STATUS.Fault HYDRAULIC, a brake more than 10 % of its maximum torque
  short of the ECU's model of a sound one (plant.ecu_model);
- C1015 wheel speed implausible: WHEEL_SPEEDS not valid once they have come, or a main wheel
  spinning faster than 1.5 x the nose wheel + 5 rad/s while the nose wheel rolls;
- C1016 aircraft data lost: under a signal map with a ``[restbus]``, a message of it not valid
  or off its ``expect`` (hil.config.restbus), from the run's first period (the node judges it
  once the run rolls, not while the nodes start up): an ECU without its aircraft data is
  degraded from the start. While C1016 is testFailed (its debounce passed, the condition still
  there) the ECU is in its degraded mode (``degraded``).

A monitor whose condition cannot be judged yet (no command, no wheel speeds this cycle) does not
report: its testNotCompleted bits stay. The memory lives as long as the process: across the
runs of ``hil brake-ecu --serve``, each run an operation cycle (``new_cycle``), the time between
two runs part of the next one.
"""

from __future__ import annotations

import struct

from hil.diag.description import Description, load_description
from hil.diag.dtc import TEST_FAILED, DtcMemory, Snapshot, status_names
from hil.diag.link import IsoTpLink
from hil.diag.server import UdsServer, parse_snapshot, snapshot_bytes
from plant.ecu_model import BrakeStatus, EcuFault

_PLAUSIBLE_RATIO, _PLAUSIBLE_MARGIN_RADPS = 1.5, 5.0
_ROLLING_RADPS = 2.0  # the nose wheel's spin above which a main wheel's is judged against it


class EcuDiagnostics:
    def __init__(self, node, nose_radius_m: float, counters, desc: Description | None = None):
        """``counters()``: the ECU's (periods, anti-skid periods, periods without a valid command,
        runs served), read when a tester asks for DID 0x0101."""
        self.desc = desc or load_description()
        self.node = node
        self.nose_radius_m = nose_radius_m
        self.counters = counters
        self.memory = DtcMemory(self.desc.dtcs)
        self._known = {d.code for d in self.desc.dtcs}
        self.fault = EcuFault.NONE
        self.speed_mps = 0.0
        self.server = UdsServer(self.desc, self.memory, self._did, lambda: self.speed_mps)
        self.link = IsoTpLink(node.bus, self.desc, self.server)
        for fid in self.link.ids:
            node.raw[fid] = self.link.feed
        self._had_command = self._had_wheels = self._had_frames = False
        self._last_cmd = (0.0, 0.0)
        self._rejected = 0

    def new_cycle(self) -> None:
        self.memory.new_cycle()
        self._had_command = self._had_wheels = self._had_frames = False
        self._rejected = self._rejected_now()

    def service(self, now_s: float) -> None:
        self.link.service(now_s)

    @property
    def degraded(self) -> bool:
        """The aircraft data's DTC is failing now, past its debounce: the ECU's degraded mode."""
        return "C1016" in self._known and bool(self.memory.status("C1016") & TEST_FAILED)

    def monitor(self, t_s: float, st: BrakeStatus, cmd, wheels, aircraft_data_bad: list[str] | None = None) -> None:
        """This period's monitors, on the ECU's status, the command it took (None: none valid),
        the wheel speeds (None: not valid) and the restbus messages it lacks (None: no restbus)."""
        self.fault = st.fault
        if cmd is not None:
            self._had_command, self._last_cmd = True, cmd
        self._had_wheels = self._had_wheels or wheels is not None
        if wheels is not None:
            self.speed_mps = wheels[0] * self.nose_radius_m
        snap = Snapshot(t_s, self.speed_mps, *self._last_cmd, st.left_applied_Nm, st.right_applied_Nm)
        rejected = self._rejected_now()
        self._had_frames = self._had_frames or rejected > 0 or self._had_command
        # None: the monitor's enable condition does not hold (nothing to judge yet): not tested
        failing = {
            "C1012": st.command_lost if self._had_command else None,
            "C1013": rejected > self._rejected if self._had_frames else None,
            "C1014": st.fault == EcuFault.HYDRAULIC,
            "C1015": (wheels is None or _implausible(wheels)) if self._had_wheels else None,
            "C1016": None if aircraft_data_bad is None else bool(aircraft_data_bad),
        }
        self._rejected = rejected
        for code, bad in failing.items():
            if code in self._known and bad is not None:
                self.memory.report(code, bad, t_s, snap)

    def report(self) -> dict:
        """The DTCs as the run's files list them (becu.json): each one's status, its bits, its snapshot."""
        out = {}
        for e in self.memory.entries.values():
            snap = e.snapshot
            out[e.spec.code] = {"status": e.status, "bits": status_names(e.status),
                                "snapshot": None if snap is None else parse_snapshot(snapshot_bytes(snap))}  # fmt: skip
        return {"dtcs": out, "uds_requests": self.server.requests, "uds_negative": {f"{k:#04x}": v for k, v in self.server.negative.items()},
                "isotp_frames_sent": self.link.sent_frames, "isotp_send_errors": self.link.send_errors}  # fmt: skip

    def _rejected_now(self) -> int:
        return sum(self.node.rejected.get("BRAKE_TORQUE_CMD", {}).values())

    def _did(self, name: str) -> bytes:
        if name == "part_number":
            return self.desc.part_number.encode()
        if name == "software_version":
            return self.desc.software_version.encode()
        if name == "ecu_mode":
            return bytes([int(self.fault), self.server.session])
        return struct.pack(">IIII", *(min(c, 0xFFFFFFFF) for c in self.counters()))


def _implausible(wheels: tuple[float, float, float]) -> bool:
    nose, left, right = wheels
    return nose > _ROLLING_RADPS and max(left, right) > _PLAUSIBLE_RATIO * nose + _PLAUSIBLE_MARGIN_RADPS
