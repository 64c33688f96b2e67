"""E2E supervision: per-frame status, the E2E_SM-style window, age; and with the codec's frames."""

from __future__ import annotations

import dataclasses

import pytest

from hil.bus.codec import RigCodec
from hil.bus.e2e import E2EStatus as S
from hil.bus.e2e import MessageSupervisor, SMState, SupervisionConfig
from hil.errors import ConfigError

CYCLE = 0.01  # s


def sup(**cfg) -> MessageSupervisor:
    return MessageSupervisor(CYCLE, SupervisionConfig(**cfg), name="TEST")


def feed(m: MessageSupervisor, counters, k0: int = 0, crc_ok: bool = True):
    """Receive ``counters`` one cycle apart from cycle k0; return statuses and states."""
    out = []
    for i, c in enumerate(counters):
        out.append((m.receive(c, crc_ok, True, (k0 + i) * CYCLE), m.state))
    return out


def test_counter_deltas_classify_like_autosar_profile_1():
    m = sup()
    assert m.receive(14, True, True, 0.00) is S.OK  # first frame: nothing to compare with
    assert m.receive(15, True, True, 0.01) is S.OK
    assert m.receive(0, True, True, 0.02) is S.OK  # wraps
    assert m.receive(0, True, True, 0.03) is S.REPEATED
    assert m.receive(2, True, True, 0.04) is S.OK_SOME_LOST  # one lost
    assert m.receive(7, True, True, 0.05) is S.WRONG_SEQUENCE  # four lost: beyond max_delta_counter 2
    assert m.receive(8, True, True, 0.06) is S.OK  # resynchronised on the jump
    assert m.receive(7, True, True, 0.07) is S.WRONG_SEQUENCE  # a step back is delta 15
    assert m.counts == dict(accepted=5, lost=1, crc=0, dlc=0, repeated=1, wrong_sequence=2, no_new_data=0)


def test_crc_and_dlc_failures_are_errors_counted_by_reason():
    m = sup()
    feed(m, [0, 1])
    assert m.receive(2, False, True, 0.02) is S.ERROR
    assert m.receive(None, False, False, 0.03) is S.ERROR
    assert m.receive(2, True, True, 0.04) is S.OK  # a corrupt frame's counter is not the reference
    assert (m.counts["crc"], m.counts["dlc"], m.counts["accepted"]) == (1, 1, 3)


def test_default_windows_nodata_valid_invalid_valid():
    m = sup()
    assert m.state is SMState.NODATA and not m.valid
    assert m.receive(0, False, True, 0.0) is S.ERROR and m.state is SMState.NODATA  # noise is not data
    assert m.receive(0, True, True, 0.01) is S.OK and m.state is SMState.VALID  # acts on the first good frame
    feed(m, [1, 2], k0=2)
    assert (m.receive(3, False, True, 0.04), m.state) == (S.ERROR, SMState.VALID)  # one error in 4 rides through
    assert (m.receive(3, False, True, 0.05), m.state) == (S.ERROR, SMState.INVALID)  # two in 4 do not
    states = [st for _, st in feed(m, [3, 4, 5, 6], k0=6)]
    # INVALID needs 2 OK and no error in the window: the two errors must leave it first
    assert states == [SMState.INVALID, SMState.INVALID, SMState.INVALID, SMState.VALID]
    assert m.valid


def test_init_is_visible_with_a_stricter_start():
    m = sup(min_ok_init=2)
    assert [st for _, st in feed(m, [0, 1])] == [SMState.INIT, SMState.VALID]
    m = sup(min_ok_init=2)
    feed(m, [0])
    assert m.receive(1, False, True, 0.01) is S.ERROR and m.state is SMState.INVALID  # max_error_init 0


def test_repeats_and_jumps_displace_good_results_from_the_window():
    m = sup()
    feed(m, [0])
    statuses = [s for s, _ in feed(m, [0, 0, 0, 0], k0=1)]
    assert statuses == [S.REPEATED] * 4 and m.state is SMState.INVALID  # a frozen sender is not valid


def test_age_beyond_max_age_cycles_is_no_new_data():
    m = sup()
    assert m.check(0.0) is S.NO_NEW_DATA  # nothing received yet
    feed(m, [0])
    assert m.check(0.02) is S.OK
    assert m.check(3 * CYCLE) is S.OK and m.usable(3 * CYCLE)  # exactly at the limit, whatever the float rounding
    assert m.check(3.5 * CYCLE) is S.NO_NEW_DATA
    assert m.counts["no_new_data"] == 1 and m.state is SMState.VALID  # one in the window so far
    assert not m.usable(3.5 * CYCLE)  # the age decides at once, the window later
    for _ in range(50):
        m.check(3.5 * CYCLE)  # asking again does not make the data older
    assert m.counts["no_new_data"] == 1
    assert m.check(6.5 * CYCLE) is S.NO_NEW_DATA
    assert m.counts["no_new_data"] == 4 and m.state is SMState.INVALID  # a window of nothing
    assert [st for _, st in feed(m, [1, 2], k0=7)] == [SMState.INVALID, SMState.VALID]
    assert m.check(8 * CYCLE) is S.OK


def test_a_late_frame_books_the_gap_without_check_calls():
    m = sup()
    feed(m, [0])
    assert m.receive(1, True, True, 10 * CYCLE) is S.OK  # the sender paused, its counter did not jump
    assert m.counts["no_new_data"] == 7  # cycles 3+ .. 10 beyond the last accepted frame
    assert m.state is SMState.INVALID  # the window saw the gap, then one OK: not yet trusted


def test_age_scales_with_the_message_cycle():
    m = MessageSupervisor(0.1, name="PLANT_STATUS")
    m.receive(0, True, True, 1.0)
    assert m.check(1.3) is S.OK and m.check(1.31) is S.NO_NEW_DATA


@pytest.mark.parametrize(
    "kw, key",
    [
        (dict(window_size=0), "window_size"),
        (dict(min_ok_valid=5), "min_ok_valid"),
        (dict(min_ok_init=0), "min_ok_init"),
        (dict(max_error_valid=-1), "max_error_valid"),
        (dict(max_delta_counter=15), "max_delta_counter"),
        (dict(max_age_cycles=0.0), "max_age_cycles"),
        (dict(max_age_cycles=float("nan")), "max_age_cycles"),
    ],
)
def test_bad_config_is_a_config_error(kw, key):
    with pytest.raises(ConfigError, match=f"SupervisionConfig: {key}: expected"):
        SupervisionConfig(**kw)


def test_config_is_frozen_and_cycle_checked():
    with pytest.raises(dataclasses.FrozenInstanceError):
        SupervisionConfig().window_size = 8  # type: ignore[misc]
    with pytest.raises(ConfigError, match="RUDDER_CMD: cycle_s"):
        MessageSupervisor(0.0, name="RUDDER_CMD")
    with pytest.raises(ConfigError, match="RUDDER_CMD: cycle_s"):
        MessageSupervisor(float("nan"), name="RUDDER_CMD")


def test_an_event_message_is_never_stale_but_its_counter_is_still_judged():
    """cycle inf (a restbus's on-change message): no age limit, so one frame an hour later is as
    fresh as the first; a repeated counter is still REPEATED and a bad CRC still an error."""
    m = MessageSupervisor(float("inf"), name="ACP_BRK_TEST")
    assert m.receive(0, True, True, 0.0) is S.OK
    assert m.check(3600.0) is not S.NO_NEW_DATA and m.counts["no_new_data"] == 0
    assert m.receive(1, True, True, 3600.0) is S.OK
    assert m.receive(1, True, True, 3601.0) is S.REPEATED
    assert m.receive(2, False, True, 3602.0) is S.ERROR
    assert m.counts["no_new_data"] == 0 and m.counts["repeated"] == 1 and m.counts["crc"] == 1, m.counts


def test_with_codec_frames():
    codec = RigCodec()
    m = MessageSupervisor(codec.cycle_time_s("RUDDER_CMD"))

    def rx(frame, t):
        d = codec.decode(frame)
        return m.receive(d.counter, d.crc_ok, d.dlc_ok, t)

    values = {"RudderAngleCmd": 2.0}
    assert rx(codec.encode("RUDDER_CMD", values, 0), 0.00) is S.OK
    assert rx(codec.encode("RUDDER_CMD", values, 0), 0.01) is S.REPEATED
    corrupt = codec.encode("RUDDER_CMD", values, 1)
    corrupt.data[0] ^= 0x01
    assert rx(corrupt, 0.02) is S.ERROR and m.counts["crc"] == 1
    assert rx(codec.encode("RUDDER_CMD", values, 2), 0.03) is S.OK_SOME_LOST
    assert rx(codec.encode("RUDDER_CMD", values, 9), 0.04) is S.WRONG_SEQUENCE
    short = codec.encode("RUDDER_CMD", values, 10)
    short.data, short.dlc = short.data[:4], 4
    assert rx(short, 0.05) is S.ERROR and m.counts["dlc"] == 1
