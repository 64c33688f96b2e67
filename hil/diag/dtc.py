"""The brake ECU's DTC memory, kept as ISO 14229-1 (annex D.2) defines a DTC's status byte.

Each DTC's monitor reports every period whether its condition holds (``report``). A condition
that holds for the DTC's debounce sets testFailed, testFailedThisOperationCycle, pendingDTC,
confirmedDTC and testFailedSinceLastClear at once, and takes the snapshot (the first since the
last clear is kept, as most ECUs keep their first occurrence). A condition gone clears
testFailed only: the DTC stays confirmed until a tester clears it (no ageing here). Every report
clears the two testNotCompleted bits. An operation cycle is one run (``new_cycle``): it clears
testFailedThisOperationCycle and sets testNotCompletedThisOperationCycle (testFailed keeps the
last result until the monitor runs again), and pendingDTC stays only if the cycle before failed.
``clear`` is ClearDiagnosticInformation's: status 0x50, no snapshot. The warning-indicator bit is not supported (the availability mask is 0x7F).

Pure: time is an argument.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hil.diag.description import DtcDef

TEST_FAILED = 0x01
TEST_FAILED_THIS_CYCLE = 0x02
PENDING = 0x04
CONFIRMED = 0x08
NOT_COMPLETED_SINCE_CLEAR = 0x10
FAILED_SINCE_CLEAR = 0x20
NOT_COMPLETED_THIS_CYCLE = 0x40
WARNING_INDICATOR = 0x80
AVAILABILITY_MASK = 0x7F  # every bit but the warning indicator
CLEARED = NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_CYCLE
STATUS_BITS = {  # as ISO 14229-1 names them, low bit first
    TEST_FAILED: "testFailed", TEST_FAILED_THIS_CYCLE: "testFailedThisOperationCycle", PENDING: "pendingDTC",
    CONFIRMED: "confirmedDTC", NOT_COMPLETED_SINCE_CLEAR: "testNotCompletedSinceLastClear",
    FAILED_SINCE_CLEAR: "testFailedSinceLastClear", NOT_COMPLETED_THIS_CYCLE: "testNotCompletedThisOperationCycle",
    WARNING_INDICATOR: "warningIndicatorRequested",
}  # fmt: skip


def status_names(status: int) -> list[str]:
    return [name for bit, name in STATUS_BITS.items() if status & bit]


@dataclass(frozen=True)
class Snapshot:
    """What the ECU saw when a DTC was confirmed (record 1 of ReadDTCInformation 0x04)."""

    t_s: float  # the run's time, s
    speed_mps: float  # the nose wheel's speed times its radius
    cmd_left_Nm: float  # the last valid command (0 before any)
    cmd_right_Nm: float
    applied_left_Nm: float
    applied_right_Nm: float


@dataclass
class _Entry:
    spec: DtcDef
    status: int = CLEARED
    since: float | None = None  # when the condition began to hold, unbroken
    snapshot: Snapshot | None = None


@dataclass
class DtcMemory:
    defs: tuple[DtcDef, ...]
    entries: dict[int, _Entry] = field(init=False)

    def __post_init__(self):
        self.entries = {d.number: _Entry(d) for d in self.defs}

    def report(self, code: str, failing: bool, t_s: float, snapshot: Snapshot) -> None:
        """The monitor's result this period: ``failing`` whether its condition holds at ``t_s``."""
        e = self._by_code(code)
        e.status &= ~(NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_CYCLE)
        if not failing:
            e.since = None
            e.status &= ~TEST_FAILED
            return
        if e.since is None:
            e.since = t_s
        if t_s - e.since >= e.spec.debounce_s - 1e-9:
            e.status |= TEST_FAILED | TEST_FAILED_THIS_CYCLE | PENDING | CONFIRMED | FAILED_SINCE_CLEAR
            if e.snapshot is None:
                e.snapshot = snapshot

    def new_cycle(self) -> None:
        """A new operation cycle (a run): the this-cycle bits start again."""
        for e in self.entries.values():
            failed = bool(e.status & TEST_FAILED_THIS_CYCLE)
            e.status = (e.status & ~TEST_FAILED_THIS_CYCLE) | NOT_COMPLETED_THIS_CYCLE  # testFailed: the last result stands
            if not failed:
                e.status &= ~PENDING
            e.since = None

    def clear(self, group: int) -> bool:
        """ClearDiagnosticInformation: 0xFFFFFF every DTC, else the one with this number; False
        for a group that is neither."""
        chosen = list(self.entries.values()) if group == 0xFFFFFF else [self.entries[group]] if group in self.entries else []
        for e in chosen:
            e.status, e.since, e.snapshot = CLEARED, None, None
        return bool(chosen)

    def matching(self, mask: int) -> list[tuple[int, int]]:
        """(number, status) of every DTC whose status has a bit of ``mask``, in the description's order."""
        return [(n, e.status & AVAILABILITY_MASK) for n, e in self.entries.items() if e.status & mask & AVAILABILITY_MASK]

    def supported(self) -> list[tuple[int, int]]:
        return [(n, e.status & AVAILABILITY_MASK) for n, e in self.entries.items()]

    def status(self, code: str) -> int:
        return self._by_code(code).status

    def snapshot(self, number: int) -> Snapshot | None:
        return self.entries[number].snapshot if number in self.entries else None

    def _by_code(self, code: str) -> _Entry:
        for e in self.entries.values():
            if e.spec.code == code:
                return e
        raise KeyError(code)
