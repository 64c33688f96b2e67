"""Scenario files: the builtins, every validation rule, and a round trip over random valid input."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.config.scenario import AIRCRAFT_BOUNDS, BOUNDS, Scenario, builtin_names, load_scenario, parse_scenario
from hil.errors import ConfigError
from plant.params import SurfacePatch, overridable_fields
from plant.presets import PRESETS
from tests.conftest import REPO

SRC = "scenarios/x.toml"
BUILTINS = ["paper-0.9-0.3", "paper-0.9-0.7"]


def minimal(**tables) -> dict:
    """The smallest valid document, with tables merged in (a table given as None is removed)."""
    data: dict = {"surface": {"mu_left": 0.9, "mu_right": 0.3}}
    for name, table in tables.items():
        if table is None:
            data.pop(name, None)
        elif isinstance(table, dict) and isinstance(data.get(name), dict):
            data[name] = {**data[name], **table}
        else:
            data[name] = table
    return data


def rejected(data: dict, key: str, source: str = SRC) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        parse_scenario(data, source)
    err = info.value
    assert err.source == source and err.key == key, str(err)
    assert str(err).startswith(f"{source}: {key}: expected "), str(err)
    assert "\n" not in str(err)
    return err


# ---------------------------------------------------------------------------------------------
# builtins


def test_builtin_names():
    assert builtin_names() == BUILTINS


@pytest.mark.parametrize("name, mu_right", [("paper-0.9-0.3", 0.3), ("paper-0.9-0.7", 0.7)])
def test_builtins_are_the_papers_runways(name, mu_right):
    s = load_scenario(name)
    assert s.source == f"builtin:{name}"
    assert s.name == f"paper 0.9/{mu_right}"
    rw = s.plant.runway
    assert (rw.width_m, rw.length_m, rw.mu_left, rw.mu_right, rw.patches) == (24.0, 3000.0, 0.9, mu_right, ())
    assert rw.mu_at(100.0, 1.0) == 0.9 and rw.mu_at(100.0, -1.0) == mu_right
    assert s.plant.initial_speed_mps == 72.0
    assert s.plant.initial_lateral_m == 0.0 and s.plant.initial_heading_rad == 0.0
    assert s.plant.crosswind_mps == 0.0 and s.plant.weathercock is False
    assert s.plant.aircraft == PRESETS["a320"]
    assert s.plant.physics_dt_s == 0.001
    assert (s.target_decel_mps2, s.control_period_s, s.max_time_s) == (2.0, 0.01, 80.0)


def test_the_two_builtins_differ_only_in_mu_right_and_name():
    a, b = (load_scenario(n) for n in BUILTINS)
    b_on_a_runway = dataclasses.replace(b.plant, runway=dataclasses.replace(b.plant.runway, mu_right=0.3))
    assert dataclasses.replace(b, name=a.name, source=a.source, plant=b_on_a_runway) == a


def test_minimal_document_takes_the_defaults():
    s = parse_scenario(minimal(), "cases/split.toml")
    assert s.name == "split"  # the file stem
    assert (s.plant.runway.width_m, s.plant.runway.length_m) == (24.0, 3000.0)
    assert s.plant.initial_speed_mps == 72.0
    assert s.plant.aircraft.name == "a320"
    assert (s.plant.physics_dt_s, s.control_period_s, s.max_time_s, s.target_decel_mps2) == (0.001, 0.01, 80.0, 2.0)


def test_ints_are_accepted_as_floats():
    s = parse_scenario(minimal(runway={"width_m": 30}, surface={"mu_left": 1}, sim={"max_time_s": 60}), SRC)
    assert s.plant.runway.width_m == 30.0 and type(s.plant.runway.width_m) is float
    assert type(s.plant.runway.mu_left) is float and type(s.max_time_s) is float


def test_heading_is_converted_to_radians():
    s = parse_scenario(minimal(initial={"heading_deg": -12.5}), SRC)
    assert s.plant.initial_heading_rad == pytest.approx(-12.5 * math.pi / 180.0)


# ---------------------------------------------------------------------------------------------
# files


def test_bad_path_lists_the_builtin_names(tmp_path):
    path = str(tmp_path / "nope.toml")
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: ")
    for name in BUILTINS:
        assert name in msg


def test_a_near_builtin_name_is_a_missing_file():
    with pytest.raises(ConfigError) as info:
        load_scenario("paper-0.9-0.5")
    assert str(info.value).startswith("paper-0.9-0.5: ") and "paper-0.9-0.3" in str(info.value)


def test_toml_syntax_error_names_file_and_line(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('[surface]\nmu_left = 0.9\nmu_right = wet\n')
    with pytest.raises(ConfigError) as info:
        load_scenario(str(path))
    msg = str(info.value)
    assert msg.startswith(f"{path}: line 3: expected valid TOML"), msg
    assert "mu_right = wet" in msg and "\n" not in msg


def test_validation_errors_name_the_file_path(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[surface]\nmu_left = "wet"\nmu_right = 0.3\n')
    with pytest.raises(ConfigError) as info:
        load_scenario(str(path))
    assert str(info.value) == f"{path}: surface.mu_left: expected a number in [0.02, 1.2], got 'wet'"


def test_a_file_round_trips_with_its_stem_as_name(tmp_path):
    path = tmp_path / "wet-patch.toml"
    path.write_text(
        "[surface]\nmu_left = 0.8\nmu_right = 0.8\n"
        "[[surface.patch]]\nx_start_m = 200\nx_end_m = 400.5\nmu_left = 0.9\nmu_right = 0.2\n"
        '[aircraft]\npreset = "b737-800"\n[model]\nweathercock = true\n[wind]\ncrosswind_mps = -4.5\n'
    )
    s = load_scenario(str(path))
    assert s.name == "wet-patch" and s.source == str(path)
    assert s.plant.runway.patches == (SurfacePatch(200.0, 400.5, 0.9, 0.2),)
    assert s.plant.aircraft == PRESETS["b737-800"]
    assert (s.plant.weathercock, s.plant.crosswind_mps) == (True, -4.5)


# ---------------------------------------------------------------------------------------------
# structure: unknown, missing, wrong type


def test_unknown_table():
    err = rejected(minimal(runwya={"width_m": 30.0}), "runwya")
    assert "runway" in err.expected


@pytest.mark.parametrize("table", ["runway", "surface", "initial", "braking", "wind", "model", "sim"])
def test_unknown_key_in_each_table(table):
    err = rejected(minimal(**{table: {"bogus_key": 1.0}}), f"{table}.bogus_key")
    assert "an unknown key" in str(err)


def test_unknown_key_is_reported_before_the_missing_key_it_misspells():
    rejected({"surface": {"mu_lefft": 0.9, "mu_right": 0.3}}, "surface.mu_lefft")


@pytest.mark.parametrize("key", ["mu_left", "mu_right"])
def test_missing_required_key(key):
    data = minimal()
    del data["surface"][key]
    err = rejected(data, f"surface.{key}")
    assert "required" in str(err)


def test_missing_surface_table():
    rejected(minimal(surface=None), "surface.mu_left")


@pytest.mark.parametrize(
    "bad, shown",
    [("wet", "'wet'"), (True, "true"), (False, "false"), ({"a": 1}, "a table"), ([0.9], "an array")],
)
def test_wrong_type_for_a_number(bad, shown):
    err = rejected(minimal(surface={"mu_left": bad}), "surface.mu_left")
    assert str(err) == f"{SRC}: surface.mu_left: expected a number in [0.02, 1.2], got {shown}"


@pytest.mark.parametrize("table", ["runway", "surface", "sim", "aircraft"])
def test_a_value_where_a_table_belongs(table):
    rejected(minimal(**{table: 3.0}), table)


@pytest.mark.parametrize("bad", [1, 0, "false", 0.0])
def test_weathercock_must_be_a_bool(bad):
    rejected(minimal(model={"weathercock": bad}), "model.weathercock")


@pytest.mark.parametrize("bad", [3, "", "   ", ["a"]])
def test_name_must_be_a_non_empty_string(bad):
    rejected(minimal(name=bad), "name")


# ---------------------------------------------------------------------------------------------
# ranges, as in the key contract: (low, high, low open, high open)

RANGES = {
    "runway.width_m": (15, 60, False, False),
    "runway.length_m": (100, 10000, True, False),
    "surface.mu_left": (0.02, 1.2, False, False),
    "surface.mu_right": (0.02, 1.2, False, False),
    "initial.speed_mps": (1, 120, True, False),
    "initial.heading_deg": (-30, 30, False, False),
    "braking.target_decel_mps2": (0, 6, True, False),
    "sim.physics_dt_s": (1e-4, 2e-3, False, False),
    "sim.max_time_s": (0.01, 600, False, False),  # at least one control period (0.01 s by default)
}
# Crosswind's range can only be tested with the fin model on, and the control period must stay a
# whole multiple of dt: both get their own tests.


def with_value(dotted: str, value) -> dict:
    table, key = dotted.split(".")
    data = minimal(**{table: {key: value}})
    if dotted == "sim.physics_dt_s":  # keep the default period out of the way
        data["sim"]["control_period_s"] = value
    return data


def boundary_cases(ranges=None):
    """(key, value, accepted) at each bound, just outside it, and in the middle."""
    for key, (lo, hi, lo_open, hi_open) in (RANGES if ranges is None else ranges).items():
        span = hi - lo
        yield pytest.param(key, lo, not lo_open, id=f"{key}=lo")
        yield pytest.param(key, hi, not hi_open, id=f"{key}=hi")
        yield pytest.param(key, lo - 1e-6 * span, False, id=f"{key}<lo")
        yield pytest.param(key, hi + 1e-6 * span, False, id=f"{key}>hi")
        yield pytest.param(key, lo + 0.5 * span, True, id=f"{key}=mid")


@pytest.mark.parametrize("key, value, ok", list(boundary_cases()))
def test_range_boundaries(key, value, ok):
    data = with_value(key, value)
    if ok:
        parse_scenario(data, SRC)
    else:
        err = rejected(data, key)
        assert repr(value) in str(err)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nan_and_inf_are_rejected(bad):
    rejected(minimal(runway={"length_m": bad}), "runway.length_m")


@pytest.mark.parametrize("preset, width, offset, ok", [
    # a320: half_track_m 3.795, so the CG may start up to 12 - 3.795 = 8.205 m off on a 24 m runway
    ("a320", 24.0, 8.2, True), ("a320", 24.0, -8.2, True), ("a320", 24.0, 8.21, False), ("a320", 24.0, -8.21, False),
    ("a320", 24.0, 11.9, False), ("a320", 50.0, 21.2, True), ("a320", 50.0, 21.21, False),
    ("b737-800", 24.0, 9.1, True), ("b737-800", 24.0, 9.15, False),  # half_track_m 2.86
])
def test_lateral_offset_keeps_both_main_gears_on_the_runway(preset, width, offset, ok):
    data = minimal(runway={"width_m": width}, initial={"lateral_offset_m": offset}, aircraft={"preset": preset})
    if ok:
        assert parse_scenario(data, SRC).plant.initial_lateral_m == offset
    else:
        err = rejected(data, "initial.lateral_offset_m")
        room = width / 2 - PRESETS[preset].half_track_m
        assert f"{room:g}" in err.expected and repr(offset) in str(err), str(err)


def test_crosswind_needs_the_weathercock_model():
    err = rejected(minimal(wind={"crosswind_mps": 5.0}), "wind.crosswind_mps")
    assert "eq. (14) has no sideslip force" in err.expected and "model.weathercock = true" in err.expected
    s = parse_scenario(minimal(wind={"crosswind_mps": 5.0}, model={"weathercock": True}), SRC)
    assert (s.plant.crosswind_mps, s.plant.weathercock) == (5.0, True)


@pytest.mark.parametrize("value, ok", [(-30, True), (30, True), (-30.01, False), (30.01, False)])
def test_crosswind_range(value, ok):
    data = minimal(wind={"crosswind_mps": value}, model={"weathercock": True})
    if ok:
        parse_scenario(data, SRC)
    else:
        rejected(data, "wind.crosswind_mps")


@pytest.mark.parametrize("dt, period, ok", [
    (0.001, 0.043, True),  # 0.043 / 0.001 is 42.99999999999999 in floats
    (0.001, 0.001, True),
    (0.0005, 0.1, True),
    (0.001, 0.0105, False),
    (0.001, 0.0005, False),  # shorter than one physics step
    (0.002, 0.2, False),  # a multiple, but longer than 0.1 s
    (0.001, 0.0, False),
    (0.001, -0.01, False),
    (0.001, 0.01 * (1 + 1e-7), False),
    (0.001, 0.01 * (1 + 1e-11), True),
])
def test_control_period_is_a_whole_multiple_of_dt(dt, period, ok):
    data = minimal(sim={"physics_dt_s": dt, "control_period_s": period})
    if ok:
        assert parse_scenario(data, SRC).control_period_s == period
    else:
        rejected(data, "sim.control_period_s")


# ---------------------------------------------------------------------------------------------
# surface patches


def patch(x0=0.0, x1=100.0, left=0.5, right=0.5) -> dict:
    return {"x_start_m": x0, "x_end_m": x1, "mu_left": left, "mu_right": right}


def test_patches_become_surface_patches_in_file_order():
    s = parse_scenario(minimal(surface={"patch": [patch(500, 600, 0.2, 0.4), patch(0, 500, 1.0, 0.05)]}), SRC)
    assert s.plant.runway.patches == (SurfacePatch(500.0, 600.0, 0.2, 0.4), SurfacePatch(0.0, 500.0, 1.0, 0.05))
    assert s.plant.runway.mu_at(550.0, -3.0) == 0.4 and s.plant.runway.mu_at(700.0, -3.0) == 0.3


@pytest.mark.parametrize("bad, key, fragment", [
    (patch(x0=-1.0), "surface.patch[0].x_start_m", "[0, 3000.0)"),
    (patch(x0=3000.0, x1=3100.0), "surface.patch[0].x_start_m", "[0, 3000.0)"),  # past the runway's end
    (patch(x0=100.0, x1=100.0), "surface.patch[0].x_end_m", "greater than x_start_m"),
    (patch(x0=100.0, x1=50.0), "surface.patch[0].x_end_m", "greater than x_start_m"),
    (patch(x1=math.inf), "surface.patch[0].x_end_m", "a number"),
    (patch(left=1.3), "surface.patch[0].mu_left", "[0.02, 1.2]"),
    (patch(right=0.0), "surface.patch[0].mu_right", "[0.02, 1.2]"),
    (patch(right="ice"), "surface.patch[0].mu_right", "a number"),
    ({**patch(), "mu": 0.5}, "surface.patch[0].mu", "one of"),
    ({k: v for k, v in patch().items() if k != "x_end_m"}, "surface.patch[0].x_end_m", "required"),
])
def test_bad_patch(bad, key, fragment):
    err = rejected(minimal(surface={"patch": [bad]}), key)
    assert fragment in err.expected or fragment in str(err.got)


def test_patch_must_be_an_array_of_tables():
    rejected(minimal(surface={"patch": patch()}), "surface.patch")
    rejected(minimal(surface={"patch": [patch(), 3]}), "surface.patch")


@pytest.mark.parametrize("spans", [
    [(0, 100), (50, 150)],
    [(50, 150), (0, 100)],
    [(0, 1000), (200, 300)],
    [(200, 300), (0, 100), (250, 260)],
])
def test_overlapping_patches(spans):
    patches = [patch(a, b) for a, b in spans]
    err = rejected(minimal(surface={"patch": patches}), f"surface.patch[{len(spans) - 1}]")
    assert "overlap" in err.expected


def test_touching_patches_are_fine():
    s = parse_scenario(minimal(surface={"patch": [patch(100, 200), patch(0, 100), patch(200, 300)]}), SRC)
    assert len(s.plant.runway.patches) == 3


# ---------------------------------------------------------------------------------------------
# aircraft


def test_preset_choice():
    assert parse_scenario(minimal(aircraft={"preset": "b737-800"}), SRC).plant.aircraft == PRESETS["b737-800"]


@pytest.mark.parametrize("bad", ["a380", "A320", 320])
def test_unknown_preset(bad):
    err = rejected(minimal(aircraft={"preset": bad}), "aircraft.preset")
    assert "'a320'" in err.expected and "'b737-800'" in err.expected


def test_override_changes_mass_and_nothing_else():
    base = PRESETS["a320"]
    got = parse_scenario(minimal(aircraft={"mass_kg": 58000}), SRC).plant.aircraft
    assert got.mass_kg == 58000.0 and base.mass_kg != 58000.0
    assert dataclasses.replace(got, mass_kg=base.mass_kg) == base


def test_override_applies_to_the_chosen_preset():
    got = parse_scenario(minimal(aircraft={"preset": "b737-800", "yaw_inertia_kgm2": 3e6}), SRC).plant.aircraft
    assert got == dataclasses.replace(PRESETS["b737-800"], yaw_inertia_kgm2=3e6)


def test_unknown_aircraft_field_lists_valid_ones():
    err = rejected(minimal(aircraft={"mass": 60000.0}), "aircraft.mass")
    named = [f for f in overridable_fields() if f in err.expected]
    assert "mass_kg" in named and len(named) >= 3


@pytest.mark.parametrize("field", ["name", "nose_gear", "rudder"])
def test_non_numeric_aircraft_fields_cannot_be_overridden(field):
    rejected(minimal(aircraft={field: 1.0}), f"aircraft.{field}")


@pytest.mark.parametrize("bad", [0, -64000.0, True, "heavy", math.nan, 1e12])
def test_override_must_be_a_number_within_its_bounds(bad):
    err = rejected(minimal(aircraft={"mass_kg": bad}), "aircraft.mass_kg")
    assert "[10000, 600000]" in err.expected, str(err)


# The aircraft class the model describes (hil.config.scenario.AIRCRAFT_BOUNDS); written out here so a
# changed bound is a visible test change: (low, high, low open, high open)
AIRCRAFT_RANGES = {
    "mass_kg": (1e4, 6e5, False, False),
    "yaw_inertia_kgm2": (1e5, 2e8, False, False),
    "nose_to_cg_m": (2, 40, False, False),
    "main_to_cg_m": (0.2, 5, False, False),
    "half_track_m": (1, 10, False, False),
    "cg_height_m": (0.5, 8, False, False),
    "wing_area_m2": (10, 1000, False, False),
    "wingspan_m": (5, 90, False, False),
    "drag_coefficient": (0.01, 0.5, False, False),
    "rudder_area_m2": (1, 150, False, False),
    "rudder_arm_m": (2, 50, False, False),
    "rudder_coefficient_per_rad": (0, 6.3, True, False),
    "fin_sideforce_per_rad": (-3, 0, False, True),
    "weathercock_cn_per_rad": (0, 1, True, False),
    "air_density_kgpm3": (0.6, 1.5, False, False),
    "gravity_mps2": (9.76, 9.84, False, False),
}


def test_every_overridable_aircraft_field_has_a_bound():
    assert set(AIRCRAFT_BOUNDS) == set(overridable_fields()) == set(AIRCRAFT_RANGES)
    for name, preset in PRESETS.items():  # the presets themselves are inside
        parse_scenario(minimal(aircraft={"preset": name, **{k: getattr(preset, k) for k in AIRCRAFT_RANGES}}), SRC)




@pytest.mark.parametrize("key, value, ok", list(boundary_cases(AIRCRAFT_RANGES)))
def test_aircraft_bounds(key, value, ok):
    # a short main-gear arm and a long nose arm keep the b < a rule and the gear-on-runway rule
    # (half_track_m up to 10 on a 60 m runway) out of the way of the bound under test
    data = minimal(aircraft={key: value}, runway={"width_m": 60.0})
    if key == "nose_to_cg_m":
        data["aircraft"]["main_to_cg_m"] = 0.2
    if ok:
        assert getattr(parse_scenario(data, SRC).plant.aircraft, key) == value
    else:
        err = rejected(data, f"aircraft.{key}")
        assert repr(value) in str(err), str(err)


@pytest.mark.parametrize("main, nose, ok", [(1.0, 11.5, True), (5.0, 5.01, True), (5.0, 5.0, False), (4.0, 3.0, False)])
def test_main_gear_behind_the_cg_closer_than_the_nose_gear(main, nose, ok):
    data = minimal(aircraft={"main_to_cg_m": main, "nose_to_cg_m": nose})
    if ok:
        parse_scenario(data, SRC)
    else:
        err = rejected(data, "aircraft.main_to_cg_m")
        assert f"{nose:g}" in err.expected and repr(main) in str(err), str(err)


@pytest.mark.parametrize("table, key, value", [
    ("aircraft", "mass_kg", 1e12),  # ran, and reported a lateral deviation of 4,900 km
    ("sim", "physics_dt_s", 1e-9),  # hung
    ("sim", "physics_dt_s", 0.01),
    ("sim", "max_time_s", 0.005),  # shorter than one control period
    ("initial", "speed_mps", 300.0),
    ("braking", "target_decel_mps2", 9.81),
])
def test_what_the_model_cannot_mean_is_rejected_naming_file_key_and_value(tmp_path, table, key, value):
    path = tmp_path / "absurd.toml"
    path.write_text(f"[surface]\nmu_left = 0.9\nmu_right = 0.3\n[{table}]\n{key} = {value!r}\n"
                    + ("control_period_s = 0.01\n" if key == "physics_dt_s" and value == 0.01 else ""))
    with pytest.raises(ConfigError) as info:
        load_scenario(str(path))
    text = str(info.value)
    assert text.startswith(f"{path}: {table}.{key}: expected a number in ") and repr(value) in text and "\n" not in text, text


def test_the_docs_list_every_bound():
    page = (REPO / "docs" / "scenarios.md").read_text()
    table = page[page.index("## Scenario bounds"):]
    table = table[: table.index("\n\n", table.index("|"))].replace("\\|", "|")  # a bar escaped in a cell
    for key, interval in BOUNDS.items():
        assert f"`{key}`" in table and interval in table, (key, interval)
    for key, interval in AIRCRAFT_BOUNDS.items():
        assert f"`aircraft.{key}`" in table and interval in table, (key, interval)


# ---------------------------------------------------------------------------------------------
# round trip over random valid documents


def in_range(lo, hi, lo_open=False):
    """Floats and ints in the range; TOML files write both."""
    ints = st.integers(math.ceil(lo), math.floor(hi)).filter(lambda v: v > lo or not lo_open)
    return st.floats(lo, hi, exclude_min=lo_open) | ints


mu = in_range(0.02, 1.2)


@st.composite
def documents(draw):
    """A valid document, and what each field must come out as."""
    width = draw(in_range(15, 60))
    dt = draw(st.floats(1e-4, 2e-3))
    steps = draw(st.integers(1, max(1, math.floor(0.1 / dt) - 1)))
    weathercock = draw(st.booleans())
    starts = sorted(draw(st.lists(st.floats(0, 99), max_size=4, unique=True)))  # within any runway (> 100 m)
    ends = starts[1:] + [draw(st.floats(starts[-1] + 1, 10000))] if starts else []
    patches = [{"x_start_m": a, "x_end_m": b, "mu_left": draw(mu), "mu_right": draw(mu)} for a, b in zip(starts, ends, strict=True)]
    draw(st.randoms()).shuffle(patches)
    full = {
        "runway": {"width_m": width, "length_m": draw(in_range(100, 10000, lo_open=True))},
        "surface": {"mu_left": draw(mu), "mu_right": draw(mu), "patch": patches},
        "initial": {
            "speed_mps": draw(in_range(1, 120, lo_open=True)),
            "lateral_offset_m": draw(st.floats(-0.24, 0.24)),  # of the width, set below: gears on the runway
            "heading_deg": draw(in_range(-30, 30)),
        },
        "braking": {"target_decel_mps2": draw(in_range(0, 6, lo_open=True))},
        "wind": {"crosswind_mps": draw(in_range(-30, 30)) if weathercock else 0.0},
        "aircraft": {"preset": draw(st.sampled_from(sorted(PRESETS))), "mass_kg": draw(st.floats(1e4, 6e5))},
        "model": {"weathercock": weathercock},
        "sim": {"physics_dt_s": dt, "control_period_s": steps * dt, "max_time_s": draw(in_range(0.1, 600))},
    }
    # Leave out optional keys and whole optional tables at random; the parser must fill in defaults.
    required = {("surface", "mu_left"), ("surface", "mu_right")}
    doc = {}
    for table, keys in full.items():
        if table != "surface" and draw(st.booleans()):
            continue
        kept = {k: v for k, v in keys.items() if (table, k) in required or draw(st.booleans())}
        if table == "sim":  # a period drawn for one dt need not be a multiple of another
            if "physics_dt_s" in kept:
                kept["control_period_s"] = keys["control_period_s"]
            else:
                kept.pop("control_period_s", None)
        doc[table] = kept
    if "lateral_offset_m" in doc.get("initial", {}):
        doc["initial"]["lateral_offset_m"] *= doc.get("runway", {}).get("width_m", 24.0)
    if doc.get("wind", {}).get("crosswind_mps", 0.0) != 0.0 and "weathercock" not in doc.get("model", {}):
        doc["model"] = {"weathercock": True}
    if draw(st.booleans()):
        doc["name"] = draw(st.text(min_size=1).filter(str.strip))
    return doc


DEFAULTS = {
    "runway": {"width_m": 24.0, "length_m": 3000.0},
    "surface": {"patch": []},
    "initial": {"speed_mps": 72.0, "lateral_offset_m": 0.0, "heading_deg": 0.0},
    "braking": {"target_decel_mps2": 2.0},
    "wind": {"crosswind_mps": 0.0},
    "aircraft": {"preset": "a320"},
    "model": {"weathercock": False},
    "sim": {"physics_dt_s": 0.001, "control_period_s": 0.01, "max_time_s": 80.0},
}


@settings(max_examples=300, deadline=None)
@given(documents())
def test_round_trip(doc):
    s = parse_scenario(doc, "runs/random-case.toml")
    want = {t: {**DEFAULTS.get(t, {}), **doc.get(t, {})} for t in DEFAULTS}
    p = s.plant
    assert isinstance(s, Scenario)
    assert s.name == doc.get("name", "random-case") and s.source == "runs/random-case.toml"
    assert (p.runway.width_m, p.runway.length_m) == (want["runway"]["width_m"], want["runway"]["length_m"])
    assert (p.runway.mu_left, p.runway.mu_right) == (doc["surface"]["mu_left"], doc["surface"]["mu_right"])
    assert p.runway.patches == tuple(
        SurfacePatch(q["x_start_m"], q["x_end_m"], q["mu_left"], q["mu_right"]) for q in want["surface"]["patch"]
    )
    assert p.initial_speed_mps == want["initial"]["speed_mps"]
    assert p.initial_lateral_m == want["initial"]["lateral_offset_m"]
    assert p.initial_heading_rad == pytest.approx(math.radians(want["initial"]["heading_deg"]), abs=1e-15)
    assert s.target_decel_mps2 == want["braking"]["target_decel_mps2"]
    assert (p.crosswind_mps, p.weathercock) == (want["wind"]["crosswind_mps"], want["model"]["weathercock"])
    preset = PRESETS[want["aircraft"]["preset"]]
    assert p.aircraft == dataclasses.replace(preset, mass_kg=want["aircraft"].get("mass_kg", preset.mass_kg))
    assert p.physics_dt_s == want["sim"]["physics_dt_s"]
    assert s.control_period_s == want["sim"]["control_period_s"]
    assert s.max_time_s == want["sim"]["max_time_s"]


def test_negative_derivative_override_keeps_its_sign():
    sc = parse_scenario({"surface": {"mu_left": 0.9, "mu_right": 0.3}, "aircraft": {"fin_sideforce_per_rad": -0.9}}, "t.toml")
    assert sc.plant.aircraft.fin_sideforce_per_rad == -0.9
    with pytest.raises(ConfigError, match="aircraft.fin_sideforce_per_rad"):
        parse_scenario({"surface": {"mu_left": 0.9, "mu_right": 0.3}, "aircraft": {"fin_sideforce_per_rad": 0.5}}, "t.toml")
