"""End-to-end protection of the rig's frames: CRC-8, alive counter, age, and a supervision window.

Pure logic: no clock, no bus. Time comes in as an argument, so the same supervisor gives the same
answers under ``lockstep`` (simulated time) and ``realtime`` (wall time).

Modelled on AUTOSAR's E2E library: a per-frame check in the style of Profile 1 (4-bit counter,
CRC-8 SAE J1850 over a data id and the payload) feeding the E2E_SM state machine, which judges
a window of recent check results. Deviations, each for a reason:

- The first frame after NODATA is judged in the same call (AUTOSAR only moves NODATA -> INIT and
  waits for the next frame), so with ``min_ok_init=1`` a lockstep run acts on its first good frame.
- Age is time, not calls: one NO_NEW_DATA enters the window per cycle time that passes beyond
  ``max_age_cycles``, however often ``check`` is called. A frame arriving after a gap first books
  the NO_NEW_DATA results the gap earned, so the window does not depend on who calls ``check``.
- A frame with a counter jump beyond ``max_delta_counter`` is rejected but becomes the new
  counter reference (as Profiles 4-7 do), so a restarted sender is accepted from its next frame.
- A frame with a good (or no) CRC and no counter (``counter`` None: a message a signal map
  declares without one) is OK: only its age and CRC are supervised, never its sequence.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import Enum

from hil.errors import ConfigError

COUNTER_MODULO = 16  # 4-bit alive counter
_AGE_SLACK = 1e-9  # s; an age of exactly max_age computed in floats must not read as too old


def _table(poly: int = 0x1D) -> tuple[int, ...]:
    # the register after shifting one byte through the polynomial (MSB first, no reflection),
    # for every byte value; a byte step is then table[reg ^ byte]. crccheck's bit loop costs
    # about 5 us a frame in pure Python, on every frame every node sends and receives.
    out = []
    for b in range(256):
        reg = b
        for _ in range(8):
            reg = ((reg << 1) ^ poly) & 0xFF if reg & 0x80 else (reg << 1) & 0xFF
        out.append(reg)
    return tuple(out)


_CRC_TABLE = _table()


def crc8(data_id: int, covered: bytes) -> int:
    """CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xorout 0xFF) over the data id, low byte first,
    then every byte of ``covered``: the frame's bytes but the CRC's own (7 of a classical frame,
    up to 63 of an FD one); equal to crccheck's ``Crc8SaeJ1850`` (a test holds it)."""
    t = _CRC_TABLE
    reg = t[0xFF ^ (data_id & 0xFF)]
    reg = t[reg ^ ((data_id >> 8) & 0xFF)]
    for b in covered:
        reg = t[reg ^ b]
    return reg ^ 0xFF


class E2EStatus(Enum):
    """The verdict on one reception (``receive``) or on the data at a time (``check``)."""

    OK = "ok"  # counter +1 (or the first frame seen)
    OK_SOME_LOST = "ok_some_lost"  # counter +2..max_delta: accepted, frames were lost
    REPEATED = "repeated"  # counter unchanged: a stuck sender or a duplicate
    WRONG_SEQUENCE = "wrong_sequence"  # counter jumped too far
    ERROR = "error"  # CRC or DLC wrong: nothing in the frame can be trusted
    NO_NEW_DATA = "no_new_data"  # no accepted frame within the allowed age


ACCEPTED = frozenset({E2EStatus.OK, E2EStatus.OK_SOME_LOST})


class SMState(Enum):
    NODATA = "nodata"  # nothing accepted yet
    INIT = "init"  # data seen, not yet trusted
    VALID = "valid"  # the window says the stream is good
    INVALID = "invalid"  # the window says the stream is not good


@dataclass(frozen=True)
class SupervisionConfig:
    """E2E_SM windows and the per-frame check limits. Defaults are the rig's, with reasons."""

    window_size: int = 4
    """Recent results judged together: 4 frames (40 ms at 10 ms) is short against the vehicle's
    seconds-long lateral dynamics yet long enough to see a pattern rather than one bad frame."""
    min_ok_init: int = 1
    """One good frame is trust enough to start: lockstep sends the first sensor frame and waits
    for commands, so demanding more would stall or delay the run against ``sil``."""
    max_error_init: int = 0
    """In INIT (a first frame seen, trust not yet established) a corrupt frame means the link is
    bad: go INVALID. Before any frame (NODATA) errors only keep the state at NODATA."""
    min_ok_valid: int = 1
    """Stay VALID while at least one of the last 4 was good; NO_NEW_DATA alone flushes this."""
    max_error_valid: int = 1
    """Ride through one corrupt frame in 4 (a controller holding 10 ms does not notice);
    two in 4 is a systematic fault."""
    min_ok_invalid: int = 2
    """Leaving INVALID needs two good frames ...;"""
    max_error_invalid: int = 0
    """... and a window clear of errors: hysteresis, so a flaky link does not toggle modes."""
    max_delta_counter: int = 2
    """One lost frame in a row is tolerated (OK_SOME_LOST); a bigger gap is WRONG_SEQUENCE."""
    max_age_cycles: float = 3.0
    """Data older than 3 cycle times is stale: covers one lost frame plus scheduling jitter of
    the realtime runner, and stays well below the controller's tolerance for a held command."""

    def __post_init__(self) -> None:
        src = "SupervisionConfig"
        if not isinstance(self.window_size, int) or self.window_size < 1:
            raise ConfigError(src, "window_size", "an integer >= 1", self.window_size)
        for key in ("min_ok_init", "max_error_init", "min_ok_valid", "max_error_valid",
                    "min_ok_invalid", "max_error_invalid"):  # fmt: skip
            v = getattr(self, key)
            low = 1 if key.startswith("min_ok") else 0  # trusting a window with no good frame is no check
            if not isinstance(v, int) or isinstance(v, bool) or not low <= v <= self.window_size:
                raise ConfigError(src, key, f"an integer in {low}..window_size ({self.window_size})", v)
        if not isinstance(self.max_delta_counter, int) or not 1 <= self.max_delta_counter < COUNTER_MODULO - 1:
            # delta 15 is -1 modulo 16: a frame from the past, never "some lost"
            raise ConfigError(src, "max_delta_counter", "an integer in 1..14", self.max_delta_counter)
        if not (isinstance(self.max_age_cycles, (int, float)) and math.isfinite(self.max_age_cycles)
                and self.max_age_cycles > 0):  # fmt: skip
            raise ConfigError(src, "max_age_cycles", "a finite number > 0", self.max_age_cycles)


class MessageSupervisor:
    """Supervises one message stream: feed every reception to ``receive``, ask ``check`` before
    using the data, read ``state``/``valid`` for the window's judgement and ``counts`` for why.

    ``counts`` keys: accepted, lost (frames missing per counter gaps), and rejections by reason:
    crc, dlc, repeated, wrong_sequence, no_new_data (cycle times beyond the allowed age).
    """

    def __init__(self, cycle_s: float, config: SupervisionConfig | None = None, name: str = "message"):
        """``cycle_s`` inf: an event message (a restbus's on-change one), whose age is no error:
        only its counter and CRC are supervised."""
        if not (isinstance(cycle_s, (int, float)) and not math.isnan(cycle_s) and cycle_s > 0):
            raise ConfigError(name, "cycle_s", "a cycle time > 0 s (inf for an event message)", cycle_s)
        self.name = name
        self.cycle_s = float(cycle_s)
        self.config = config or SupervisionConfig()
        self._max_age_s = self.config.max_age_cycles * self.cycle_s
        self._window: deque[E2EStatus] = deque(maxlen=self.config.window_size)
        self._state = SMState.NODATA
        self._last_counter: int | None = None
        self._last_accepted_t: float | None = None
        self._stale_booked = 0  # NO_NEW_DATA results already booked since the last accepted frame
        self._last_status = E2EStatus.NO_NEW_DATA
        self.counts = dict.fromkeys(
            ("accepted", "lost", "crc", "dlc", "repeated", "wrong_sequence", "no_new_data"), 0
        )

    @property
    def state(self) -> SMState:
        return self._state

    @property
    def valid(self) -> bool:
        return self._state is SMState.VALID

    def usable(self, t_s: float) -> bool:
        """Fresh (``check`` is not NO_NEW_DATA) and trusted (``valid``): whether to act on the
        last accepted values at ``t_s``. The window alone lags a timeout by up to a window of
        cycles, since NO_NEW_DATA is not an error to E2E_SM; this does not."""
        return self.check(t_s) is not E2EStatus.NO_NEW_DATA and self._state is SMState.VALID

    def receive(self, counter: int | None, crc_ok: bool, dlc_ok: bool, t_s: float) -> E2EStatus:
        """Classify one received frame at time ``t_s`` and feed the result to the window."""
        self._book_stale(t_s)
        if not dlc_ok:
            status, reason = E2EStatus.ERROR, "dlc"
        elif not crc_ok:
            status, reason = E2EStatus.ERROR, "crc"
        elif counter is None:
            # a message whose DBC has no counter (a signal map may say so): nothing to put in
            # sequence, so each sound frame counts as new and only its age is supervised
            status, reason = E2EStatus.OK, None
        elif self._last_counter is None:
            status, reason = E2EStatus.OK, None
        else:
            delta = (counter - self._last_counter) % COUNTER_MODULO
            if delta == 0:
                status, reason = E2EStatus.REPEATED, "repeated"
            elif delta == 1:
                status, reason = E2EStatus.OK, None
            elif delta <= self.config.max_delta_counter:
                status, reason = E2EStatus.OK_SOME_LOST, None
                self.counts["lost"] += delta - 1
            else:
                status, reason = E2EStatus.WRONG_SEQUENCE, "wrong_sequence"
        if status is not E2EStatus.ERROR and counter is not None:
            self._last_counter = counter % COUNTER_MODULO  # resynchronise, also on WRONG_SEQUENCE
        if status in ACCEPTED:
            self.counts["accepted"] += 1
            self._last_accepted_t = t_s
            self._stale_booked = 0
        else:
            self.counts[reason] += 1
        self._last_status = status
        self._feed(status)
        return status

    def check(self, t_s: float) -> E2EStatus:
        """NO_NEW_DATA if no frame was accepted within ``max_age_cycles`` cycle times before
        ``t_s`` (or none ever was); otherwise the status of the last reception."""
        if self._last_accepted_t is None or t_s - self._last_accepted_t > self._max_age_s + _AGE_SLACK:
            self._book_stale(t_s)
            return E2EStatus.NO_NEW_DATA
        return self._last_status

    def _book_stale(self, t_s: float) -> None:
        # Before the first accepted frame nothing is overdue: the sender may not have started,
        # and the state (NODATA) already says so.
        if self._last_accepted_t is None:
            return
        over = t_s - self._last_accepted_t - self._max_age_s
        if over <= _AGE_SLACK:
            return
        due = int((over - _AGE_SLACK) / self.cycle_s) + 1  # one at the limit, one per cycle after
        new = due - self._stale_booked
        if new <= 0:
            return
        self.counts["no_new_data"] += new
        for _ in range(min(new, self.config.window_size)):  # more would not change the window
            self._feed(E2EStatus.NO_NEW_DATA)
        self._stale_booked = due

    def _feed(self, status: E2EStatus) -> None:
        """E2E_SMCheck: add the result to the window, then move by its OK and ERROR counts."""
        cfg = self.config
        if self._state is SMState.NODATA:
            if status in (E2EStatus.ERROR, E2EStatus.NO_NEW_DATA):
                return
            self._state = SMState.INIT  # and judge this same result below (see module docstring)
        self._window.append(status)
        ok = sum(1 for s in self._window if s in ACCEPTED)
        err = sum(1 for s in self._window if s is E2EStatus.ERROR)
        if self._state is SMState.INIT:
            if err <= cfg.max_error_init and ok >= cfg.min_ok_init:
                self._state = SMState.VALID
            elif err > cfg.max_error_init:
                self._state = SMState.INVALID
        elif self._state is SMState.VALID:
            if err > cfg.max_error_valid or ok < cfg.min_ok_valid:
                self._state = SMState.INVALID
        elif err <= cfg.max_error_invalid and ok >= cfg.min_ok_invalid:
            self._state = SMState.VALID
