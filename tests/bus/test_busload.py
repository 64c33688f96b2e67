"""``hil busload``: the ICD's worst-case load, and the load measured in logs python-can writes."""

from __future__ import annotations


import can
import pytest

from hil.bus.codec import RigCodec
from hil.bus.dbc import load_database
from hil.bus.load import frame_bits, measured_load, worst_case_load
from hil.errors import ConfigError
from tests.conftest import hil


@pytest.fixture(scope="module")
def db():
    return load_database()


def test_frame_bits_follow_canframelen():
    assert [frame_bits(n) for n in (0, 1, 8)] == [55, 65, 135]
    assert frame_bits(8, extended=True) == 160


def test_worst_case_load_at_500k_is_under_a_quarter(db):
    total, rows = worst_case_load(db, 500_000)
    table = ", ".join(f"{r.name} {r.bits}b x {r.rate_hz:g} Hz" for r in rows)
    assert total <= 0.25, f"worst-case load {100 * total:.2f} % at 500 kbit/s exceeds 25 %: {table}"
    # by hand: six 100 Hz and two 10 Hz messages of 135 bits = 83,700 bit/s
    assert total == pytest.approx(83_700 / 500_000), f"{100 * total:.2f} %"
    assert worst_case_load(db, 1_000_000)[0] == pytest.approx(83_700 / 1_000_000)
    assert all(r.bits == 135 and r.dlc == 8 for r in rows)


def write_log(path, seconds: float = 2.0, drop: str | None = None, stray: bool = False) -> int:
    """Every message at its DBC rate for ``seconds``, as a python-can logger writes it."""
    codec = RigCodec()
    n = 0
    with can.Logger(path) as log:
        for k in range(round(seconds / 0.01)):
            for name in codec.message_names():
                if name == drop or k % round(codec.cycle_time_s(name) / 0.01):
                    continue
                msg = codec.encode(name, {s: 0 for s in codec.signal_names(name)}, k)
                msg.timestamp = 1000.0 + k * 0.01
                log.on_message_received(msg)
                n += 1
            if stray and k % 10 == 0:
                log.on_message_received(can.Message(timestamp=1000.0 + k * 0.01, arbitration_id=0x7FF, is_extended_id=False, data=b"\0\0"))
                n += 1
    return n


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_measured_load_of_a_log_matches_the_dbc(db, tmp_path, suffix):
    path = tmp_path / f"bus{suffix}"
    write_log(path, seconds=2.0)
    total, rows = measured_load(path, db, 500_000)
    worst = worst_case_load(db, 500_000)[0]
    # the span is first to last frame, 1.99 s for 200 frames: 200/199 of the rate
    assert total == pytest.approx(worst * 200 / 199, rel=1e-3), f"measured {100 * total:.3f} %, worst case {100 * worst:.3f} %"
    for r in rows:
        assert r.frames == round(2.0 * r.dbc_rate_hz), r.name
        assert r.rate_hz == pytest.approx(r.frames / 1.99, rel=1e-6), r.name


def test_measured_load_shows_missing_and_unknown_ids(db, tmp_path):
    path = tmp_path / "bus.log"
    write_log(path, seconds=1.0, drop="RUDDER_CMD", stray=True)
    _, rows = measured_load(path, db, 500_000)
    by_id = {r.frame_id: r for r in rows}
    assert by_id[0x210].frames == 0 and by_id[0x210].name == "RUDDER_CMD"
    assert by_id[0x7FF].name is None and by_id[0x7FF].frames == 10
    assert by_id[0x7FF].bits_per_s == pytest.approx(10 * frame_bits(2) / 0.99)


def test_errors_are_config_errors(db, tmp_path):
    with pytest.raises(ConfigError, match="missing.log: file"):
        measured_load(tmp_path / "missing.log", db, 500_000)
    odd = tmp_path / "bus.xyz"
    odd.write_text("nothing")
    with pytest.raises(ConfigError, match="bus.xyz: format"):
        measured_load(odd, db, 500_000)
    one = tmp_path / "one.log"
    one.write_text("(1.000000) vcan0 110#0000000000000000\n")
    with pytest.raises(ConfigError, match="one.log: frames: expected frames spanning a positive time"):
        measured_load(one, db, 500_000)


def test_command_prints_the_figures(tmp_path):
    path = tmp_path / "bus.log"
    write_log(path, seconds=1.0)
    out = hil("busload", "--log", str(path), ok=True, timeout=120).stdout
    assert "WHEEL_SPEEDS" in out and "16.74 %" in out and "8.37 %" in out
    assert "measured, 620 frames" in out
    p = hil("busload", "--dbc", str(tmp_path / "nope.dbc"), timeout=120)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "nope.dbc: file" in p.stderr, p.stderr
