"""``hil check``'s judgement of a bus: does every message of the DBC arrive at its cycle time,
with a good CRC and a counter in sequence?

The first thing to run on a bench after cabling. Pure bookkeeping: ``BusCheck.observe`` takes
each received frame with its receive timestamp (the bus's own, kernel-stamped on SocketCAN and
udp_multicast), ``report`` judges. No clock is read here.

Per message, over the listening window:

- **rate**: the mean period between first and last frame against ``GenMsgCycleTime``; off by
  more than the tolerance is a violation (a message 50 % late reads +50 %). Frames counted
  against the window's length as well, so a stream that stops half-way is caught too.
- **missing**: fewer than two frames (no period to measure).
- **CRC and DLC**: every frame through the codec; any bad one is a violation. A message whose
  map declares no CRC is not checked for one ("-" in the table).
- **counter**: each sound frame's alive counter against the previous one; a repeat or a jump
  is a violation (on a healthy bus there is neither). No counter: not checked.
- **jitter**: p50/p99/max of abs(period - cycle time), reported, not judged: on udp_multicast
  or a loaded host it measures the software, not the bus.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import can
import numpy as np

from hil.bus.codec import RigCodec, frame_key, id_text
from hil.errors import ConfigError

DEFAULT_TOLERANCE = 0.10  # of the cycle time: a real ECU's clock and scheduling stay well inside


@dataclass(frozen=True)
class CheckConfig:
    duration_s: float
    tolerance: float = DEFAULT_TOLERANCE  # fraction of the cycle time
    messages: tuple[str, ...] = ()  # logical names to judge; empty: every message of the codec

    def __post_init__(self) -> None:
        if not (isinstance(self.duration_s, (int, float)) and 0 < self.duration_s < float("inf")):
            raise ConfigError("--duration", "seconds", "a number of seconds > 0", self.duration_s)
        if not (isinstance(self.tolerance, (int, float)) and 0 < self.tolerance < 1):
            raise ConfigError("--tolerance", "percent", "a percentage in (0, 100)", self.tolerance * 100)


@dataclass(frozen=True)
class MessageReport:
    name: str
    physical: str
    frame_id: int
    cycle_ms: float | None  # None: an on-change (event) message, whose period is not judged
    frames: int
    expected_frames: float | None
    period_ms: float | None  # mean, first to last frame
    rate_error_pct: float | None  # (mean period / cycle - 1) * 100
    jitter_p50_ms: float | None
    jitter_p99_ms: float | None
    jitter_max_ms: float | None
    crc_errors: int | None  # None: the message has no CRC
    dlc_errors: int
    counter_errors: int | None  # None: the message has no counter
    decode_errors: int  # a sound frame whose values cantools cannot decode or the DBC's range excludes
    problems: tuple[str, ...] = field(default=())
    frame: str = "CAN 8 B"  # the DBC's frame format (RigCodec.frame_format): CAN, CAN FD, CAN FD BRS, and its length
    late_frames: int = 0  # frames that came more than half a cycle after their cycle was due (a period > 1.5 cycles)

    @property
    def ok(self) -> bool:
        return not self.problems


@dataclass(frozen=True)
class CheckReport:
    bus: str
    duration_s: float
    tolerance: float
    messages: tuple[MessageReport, ...]
    unknown_frames: int  # ids the DBC does not define

    @property
    def ok(self) -> bool:
        return all(m.ok for m in self.messages)

    def to_dict(self) -> dict:
        return {
            "bus": self.bus, "duration_s": self.duration_s, "tolerance_pct": self.tolerance * 100, "ok": self.ok,
            "unknown_frames": self.unknown_frames,
            "messages": {m.name: {**asdict(m), "ok": m.ok, "problems": list(m.problems)} for m in self.messages},
        }  # fmt: skip


class _Stream:
    __slots__ = ("times", "crc", "dlc", "decode", "counter_errors", "last_counter")

    def __init__(self) -> None:
        self.times: list[float] = []
        self.crc = self.dlc = self.decode = self.counter_errors = 0
        self.last_counter: int | None = None


class BusCheck:
    def __init__(self, codec: RigCodec, config: CheckConfig):
        self.codec = codec
        self.config = config
        names = config.messages or codec.message_names()
        for n in names:
            if n not in codec.message_names():
                raise ConfigError("--messages", "message", f"messages of the DBC ({', '.join(codec.message_names())})", n)
        self.names = tuple(names)
        self._ids = {codec.frame_id(n): n for n in self.names}
        self._all_ids = {codec.frame_id(n) for n in codec.message_names()}
        self._streams = {n: _Stream() for n in self.names}
        self.unknown = 0

    def observe(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            return
        key = frame_key(msg)
        name = self._ids.get(key)
        if name is None:
            if key not in self._all_ids:
                self.unknown += 1
            return
        st = self._streams[name]
        st.times.append(msg.timestamp)
        dec = self.codec.decode(msg)
        if dec.reason == "dlc":
            st.dlc += 1
        elif dec.reason == "crc":
            st.crc += 1
        elif dec.reason is not None:
            st.decode += 1
        if dec.crc_ok and dec.counter is not None:
            if st.last_counter is not None and (dec.counter - st.last_counter) % 16 != 1:
                st.counter_errors += 1
            st.last_counter = dec.counter

    def report(self, bus: str = "") -> CheckReport:
        tol = self.config.tolerance
        out = []
        for name in self.names:
            st = self._streams[name]
            cycle_s = self.codec.cycle_time_s(name)
            e2e = self.codec.e2e(name)
            ts = np.asarray(st.times)
            event = self.codec.is_event(name)  # on change: any number of frames, at any time, is right
            expected = None if event else self.config.duration_s / cycle_s
            period = rate_err = j50 = j99 = jmax = None
            late = 0
            problems = []
            if event:
                pass  # neither missing nor late: only its CRC and counter below
            elif ts.size < 2:
                problems.append("missing" if ts.size == 0 else "1 frame only")
            else:
                periods = np.diff(ts)
                period = float((ts[-1] - ts[0]) / (ts.size - 1))
                rate_err = (period / cycle_s - 1.0) * 100
                err = np.abs(periods - cycle_s) * 1e3
                j50, j99, jmax = (float(np.percentile(err, q)) for q in (50, 99, 100))
                late = int((periods > 1.5 * cycle_s).sum())
                if abs(rate_err) > tol * 100:
                    problems.append(f"period {period * 1e3:.2f} ms vs {cycle_s * 1e3:g} ms ({rate_err:+.1f} %)")
                elif ts.size + 1 < (1 - tol) * expected:  # the +1: a window cuts a stream at both ends
                    problems.append(f"{ts.size} frames in {self.config.duration_s:g} s, {expected:.0f} expected")
            crc = None if e2e.crc_signal is None else st.crc
            counter = None if e2e.counter_signal is None else st.counter_errors
            for label, n in (("CRC", crc), ("DLC", st.dlc), ("counter", counter), ("decode/range", st.decode)):
                if n:
                    problems.append(f"{n} {label} errors")
            out.append(MessageReport(
                name=name, physical=self.codec.physical_name(name), frame_id=self.codec.frame_id(name),
                cycle_ms=None if event else cycle_s * 1e3, frames=int(ts.size), expected_frames=expected,
                period_ms=None if period is None else period * 1e3,
                rate_error_pct=rate_err, jitter_p50_ms=j50, jitter_p99_ms=j99, jitter_max_ms=jmax, crc_errors=crc,
                dlc_errors=st.dlc, counter_errors=counter, decode_errors=st.decode, problems=tuple(problems),
                frame=self.codec.frame_format(name), late_frames=late,
            ))  # fmt: skip
        return CheckReport(bus, self.config.duration_s, tol, tuple(out), self.unknown)


def listen(bus: can.BusABC, check: BusCheck, duration_s: float, clock, stop=lambda: False) -> None:
    """Feed every frame ``bus`` receives for ``duration_s`` (by ``clock``, monotonic) to ``check``."""
    deadline = clock() + duration_s
    while not stop() and (left := deadline - clock()) > 0:
        msg = bus.recv(min(left, 0.1))
        if msg is not None:
            check.observe(msg)


def _cycle(ms: float | None) -> str:
    return "event" if ms is None else f"{ms:4.0f}ms"


def _num(v: float | None, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def table(report: CheckReport) -> str:
    """The report as a fixed-width table, one line per message and a verdict line."""
    head = (f"{'message':18s} {'id':>11s} {'on wire':12s} {'frame':15s} {'cycle':>6s} {'frames':>7s} {'period':>9s} {'rate':>7s} "
            f"{'jitter p50/p99/max ms':>22s} {'crc':>4s} {'ctr':>4s}  verdict")  # fmt: skip
    lines = [head, "-" * len(head)]
    for m in report.messages:
        jitter = "-" if m.jitter_p50_ms is None else f"{m.jitter_p50_ms:.2f}/{m.jitter_p99_ms:.2f}/{m.jitter_max_ms:.2f}"
        physical = "" if m.physical == m.name else m.physical
        lines.append(
            f"{m.name:18s} {id_text(m.frame_id):>11s} {physical:12s} {m.frame:15s} {_cycle(m.cycle_ms):>6s} {m.frames:7d} "
            f"{_num(m.period_ms, '.3f'):>7s}ms {_num(m.rate_error_pct, '+.2f'):>6s}% {jitter:>22s} "
            f"{_num(m.crc_errors, 'd'):>4s} {_num(m.counter_errors, 'd'):>4s}  {'ok' if m.ok else 'FAIL: ' + '; '.join(m.problems)}"
        )  # fmt: skip
    bad = [m.name for m in report.messages if not m.ok]
    verdict = "healthy" if not bad else f"{len(bad)} of {len(report.messages)} messages violate: {', '.join(bad)}"
    lines.append(f"{report.bus}, {report.duration_s:g} s, tolerance {report.tolerance * 100:g} %: {verdict}"
                 + (f"; {report.unknown_frames} frames of ids the DBC does not define" if report.unknown_frames else ""))  # fmt: skip
    return "\n".join(lines)
