"""Parameter store: PX4's definitions, validation on set, persistence, observers, wire encoding."""

import logging
import math
import struct
from dataclasses import dataclass
from pathlib import Path

import pytest

from firmware_bridge.airframe_params import px4_defaults
from firmware_bridge.param_defs import (
    MAV_PARAM_TYPE_INT32,
    MAV_PARAM_TYPE_REAL32,
    ParamDef,
    ParamDefinitionError,
    SetStatus,
    load_definitions,
    parse_tsv,
)
from firmware_bridge.params import (
    DEG,
    ParamStore,
    bind,
    decode_bytewise,
    decode_bytewise_bytes,
    encode_bytewise,
    encode_bytewise_bytes,
    param_names,
    param_type_from_mav,
)
from sitl import Airframe

X500_DEFAULTS = px4_defaults(Airframe.load("x500"))  # what the built-in autopilot flies the x500 with

SHARED_TSV = Path(__file__).resolve().parents[2] / "shared" / "specs" / "px4_params.tsv"
PACKAGED_TSV = Path(__file__).resolve().parents[1] / "firmware_bridge" / "px4_params.tsv"
EXTRA_TSV = PACKAGED_TSV.with_name("px4_params_extra.tsv")

# Names QGroundControl reads (docs/qgc.md §4.4 and §12) and MAVSDK's param plugin uses.
GCS_NAMES = """
SYS_AUTOSTART SYS_AUTOCONFIG MAV_SYS_ID MAV_TYPE SYS_HITL SYS_HAS_MAG SYS_HAS_GPS SYS_HAS_BARO
CAL_GYRO0_ID CAL_ACC0_ID CAL_MAG0_ID CAL_MAG1_ID CAL_MAG2_ID CAL_MAG0_ROT CAL_MAG1_ROT CAL_MAG2_ROT
SENS_BOARD_ROT SENS_DPRES_OFF COM_RC_IN_MODE RC_MAP_ROLL RC_MAP_PITCH RC_MAP_THROTTLE RC_MAP_YAW
RC_MAP_FLAPS RC_MAP_AUX1 RC_MAP_AUX2 RC_MAP_FLTMODE COM_FLTMODE1 COM_FLTMODE2 COM_FLTMODE3
COM_FLTMODE4 COM_FLTMODE5 COM_FLTMODE6 BAT1_SOURCE BAT1_N_CELLS BAT1_V_CHARGED BAT1_V_EMPTY
BAT_LOW_THR BAT_CRIT_THR BAT_EMERGEN_THR COM_LOW_BAT_ACT COM_RC_LOSS_T NAV_RCL_ACT NAV_DLL_ACT
COM_DL_LOSS_T COM_DISARM_LAND RTL_RETURN_ALT RTL_DESCEND_ALT RTL_LAND_DELAY GF_ACTION
GF_MAX_HOR_DIST GF_MAX_VER_DIST CP_DIST MPC_LAND_SPEED MPC_XY_VEL_MAX MPC_XY_CRUISE
MIS_TAKEOFF_ALT NAV_ACC_RAD MPC_XY_VEL_ALL MPC_Z_VEL_ALL MC_ROLL_P MC_PITCH_P MC_YAW_P
MC_ROLLRATE_K MC_ROLLRATE_I MC_ROLLRATE_D MC_PITCHRATE_K MC_PITCHRATE_I MC_PITCHRATE_D
MC_YAWRATE_K MC_YAWRATE_I MC_AIRMODE THR_MDL_FAC MPC_XY_P MPC_Z_P MPC_POS_MODE COM_OBS_AVOID
SDLOG_MODE RTL_PLD_MD SYS_VEHICLE_RESP SYS_FAILURE_EN RC_MAP_ARM_SW RC_MAP_KILL_SW
RC_MAP_LOITER_SW RC_MAP_OFFB_SW RC_MAP_RETURN_SW RC_MAP_GEAR_SW RC_ARMSWITCH_TH RC_GEAR_TH
RC_KILLSWITCH_TH RC_LOITER_TH RC_OFFB_TH RC_RETURN_TH
""".split()


@pytest.fixture(scope="module")
def x500_defs():
    return load_definitions(X500_DEFAULTS)


@pytest.fixture
def store(x500_defs):
    return ParamStore(x500_defs)


@pytest.fixture
def state_file(tmp_path):
    return tmp_path / "eeprom" / "params.tsv"


class Recorder:
    def __init__(self):
        self.calls = []

    def __call__(self, name, value):
        self.calls.append((name, value))


# --- definitions --------------------------------------------------------------------------------
def test_definitions_load_sorted_unique_and_short(x500_defs):
    names = [d.name for d in x500_defs]
    main = {d.name for d in parse_tsv(PACKAGED_TSV.read_text(), "px4_params.tsv")}
    extra = {d.name for d in parse_tsv(EXTRA_TSV.read_text(), "px4_params_extra.tsv")}
    assert len(main) == 427 and extra and not main & extra
    assert set(names) == main | extra
    assert names == sorted(names)
    assert len(set(names)) == len(names)
    assert all(0 < len(n) <= 16 for n in names)
    assert {d.type for d in x500_defs} == {"INT32", "REAL32"}
    for d in x500_defs:
        assert type(d.default) is (int if d.type == "INT32" else float), d.name


def test_every_name_a_ground_station_reads_exists(x500_defs):
    names = {d.name for d in x500_defs}
    assert [n for n in GCS_NAMES if n not in names] == []


def test_indices_are_stable_between_loads_and_stores(x500_defs):
    again = load_definitions(X500_DEFAULTS)
    assert [d.name for d in again] == [d.name for d in x500_defs]
    a, b = ParamStore(x500_defs), ParamStore(reversed(again))
    for i, d in enumerate(x500_defs):
        assert a.index_of(d.name) == b.index_of(d.name) == i
        assert a.definition(i) == d and a.definition(d.name) is a.definition(i)
    assert a.count == len(a) == len(x500_defs)
    assert [n for n, _ in a.items()] == [d.name for d in x500_defs]


def test_name_longer_than_16_is_refused():
    ParamDef("A234567890123456", "INT32", 0)
    with pytest.raises(ParamDefinitionError):
        ParamDef("A2345678901234567", "INT32", 0)
    with pytest.raises(ParamDefinitionError):
        ParamDef("HAS SPACE", "INT32", 0)


def test_bad_definitions_are_refused():
    with pytest.raises(ParamDefinitionError):
        ParamDef("X", "UINT8", 0)  # type: ignore[arg-type]
    with pytest.raises(ParamDefinitionError):
        ParamDef("X", "INT32", 1.5)
    with pytest.raises(ParamDefinitionError):
        ParamDef("X", "REAL32", 2.0, min=0.0, max=1.0)
    with pytest.raises(ParamDefinitionError):
        ParamDef("X", "INT32", 3, values={0: "a", 1: "b"})
    with pytest.raises(ParamDefinitionError, match="t.tsv:3"):
        parse_tsv("name\ttype\tdefault\nA\tInt32\t0\nB\tFloat\tabc\n", "t.tsv")


def test_x500_defaults_applied(x500_defs):
    generic = {d.name: d.default for d in load_definitions()}
    x500 = {d.name: d.default for d in x500_defs}
    assert (generic["MPC_THR_HOVER"], generic["NAV_DLL_ACT"], generic["CA_ROTOR_COUNT"]) == (0.5, 0, 0)
    assert x500["MPC_THR_HOVER"] == 0.59  # the x500's hover thrust fraction, 0.592 (x500.toml)
    assert x500["NAV_DLL_ACT"] == 2
    assert x500["CA_ROTOR_COUNT"] == 4
    rotors = [(x500[f"CA_ROTOR{i}_PX"], x500[f"CA_ROTOR{i}_PY"], x500[f"CA_ROTOR{i}_KM"]) for i in range(4)]
    # derived from x500.toml's rotor positions and spins (km = +-moment_per_thrust_m, + for CCW)
    assert rotors == [(0.174, 0.174, 0.016), (-0.174, -0.174, 0.016), (0.174, -0.174, -0.016), (-0.174, 0.174, -0.016)]
    assert x500["RTL_RETURN_ALT"] == generic["RTL_RETURN_ALT"] == 60.0  # the TSV's default wins


def test_x500_defaults_satisfy_qgc_setup_checks(store):
    """docs/qgc.md §4.4.1: what QGC wants at parameter load so no 'setup required' appears."""
    assert store.get("SYS_AUTOSTART") != 0
    assert store.get("CAL_GYRO0_ID") != 0 and store.get("CAL_ACC0_ID") != 0
    assert store.get("CAL_MAG0_ID") != 0
    assert store.get("COM_RC_IN_MODE") == 1
    assert store.get("SYS_HITL") == 0
    bat = [store.get(n) for n in ("BAT1_V_CHARGED", "BAT1_V_EMPTY", "BAT1_N_CELLS")]
    assert store.get("BAT1_SOURCE") == -1 or all(v != 0 for v in bat)
    assert store.get("MAV_TYPE") == 2


def test_bad_override_raises():
    with pytest.raises(ParamDefinitionError, match="NO_SUCH_PARAM"):
        load_definitions({"NO_SUCH_PARAM": 1})
    with pytest.raises(ParamDefinitionError, match="MPC_THR_HOVER"):
        load_definitions({"MPC_THR_HOVER": 0.95})


@pytest.mark.parametrize("overrides", [None, X500_DEFAULTS], ids=["generic", "x500"])
def test_every_default_within_its_own_limits(overrides):
    for d in load_definitions(overrides):
        if d.min is not None:
            assert d.default >= d.min, d.name
        if d.max is not None:
            assert d.default <= d.max, d.name
        if d.enforces_values:
            assert d.default in d.values, d.name


def test_packaged_tsv_is_the_shared_one():
    if not SHARED_TSV.is_file():
        pytest.skip("no shared specs next to this checkout")
    assert PACKAGED_TSV.read_bytes() == SHARED_TSV.read_bytes()


# --- set, validation, observers --------------------------------------------------------------------
def test_set_in_range_stores_and_notifies(store):
    everything, hover_only = Recorder(), Recorder()
    store.subscribe(everything)
    store.subscribe(hover_only, names=["MPC_THR_HOVER"])
    r = store.set("MPC_THR_HOVER", 0.55)
    assert r.ok and r.status is SetStatus.OK and r.value == 0.55 and r.reason == ""
    assert store.get("MPC_THR_HOVER") == 0.55
    assert store.set("COM_RC_IN_MODE", 3).ok
    assert store.get("COM_RC_IN_MODE") == 3
    assert everything.calls == [("MPC_THR_HOVER", 0.55), ("COM_RC_IN_MODE", 3)]
    assert hover_only.calls == [("MPC_THR_HOVER", 0.55)]


def test_int32_takes_integral_floats_as_int(store):
    assert store.set("SYS_AUTOSTART", 4002.0).ok
    assert store.get("SYS_AUTOSTART") == 4002 and type(store.get("SYS_AUTOSTART")) is int


def test_limits_compare_as_float32(store):
    """A GCS sends the float32 nearest MPC_THR_HOVER's max 0.8, which as a double is > 0.8."""
    max_f32 = struct.unpack("<f", struct.pack("<f", 0.8))[0]
    assert max_f32 > 0.8
    assert store.set("MPC_THR_HOVER", max_f32).ok


@pytest.mark.parametrize(
    "name, value, status",
    [
        ("MPC_THR_HOVER", 0.81, SetStatus.ABOVE_MAX),
        ("MPC_THR_HOVER", 0.05, SetStatus.BELOW_MIN),
        ("MPC_THR_HOVER", math.nan, SetStatus.NOT_FINITE),
        ("MPC_THR_HOVER", math.inf, SetStatus.NOT_FINITE),
        ("RTL_RETURN_ALT", 1e39, SetStatus.NOT_FINITE),  # finite double, no float32
        ("MPC_THR_HOVER", "0.5", SetStatus.WRONG_TYPE),
        ("MPC_THR_HOVER", None, SetStatus.WRONG_TYPE),
        ("COM_RC_IN_MODE", True, SetStatus.WRONG_TYPE),
        ("COM_RC_IN_MODE", 1.5, SetStatus.NOT_INTEGRAL),
        ("COM_RC_IN_MODE", math.nan, SetStatus.NOT_INTEGRAL),
        ("COM_RC_IN_MODE", 5, SetStatus.ABOVE_MAX),
        ("SYS_AUTOSTART", -1, SetStatus.BELOW_MIN),
        ("COM_ARM_AUTH_ID", 2**31, SetStatus.ABOVE_MAX),  # unbounded, but INT32
        ("NAV_DLL_ACT", 4, SetStatus.NOT_IN_VALUES),  # in 0..6, but PX4 has no action 4
        ("NO_SUCH_PARAM", 1, SetStatus.UNKNOWN_NAME),
    ],
)
def test_refused_set_changes_nothing(x500_defs, state_file, name, value, status):
    store = ParamStore(x500_defs, state_file)
    rec = Recorder()
    store.subscribe(rec)
    before = store.items()
    r = store.set(name, value)
    assert not r.ok and r.status is status
    assert r.reason
    assert r.status.mav_param_error != 0
    assert r.value == (None if status is SetStatus.UNKNOWN_NAME else store.get(name))
    assert store.items() == before
    assert rec.calls == []
    assert not state_file.exists()


def test_refusal_maps_to_mav_param_error(store):
    assert store.set("NO_SUCH_PARAM", 1).status.mav_param_error == 1  # DOES_NOT_EXIST
    assert store.set("MPC_THR_HOVER", 2.0).status.mav_param_error == 2  # VALUE_OUT_OF_RANGE
    assert store.set("MPC_THR_HOVER", 0.5).status.mav_param_error == 0


def test_enum_enforced_but_bitmask_not():
    plain = ParamDef("PLAIN", "INT32", 0, values={0: "Off", 1: "On", 3: "Auto"})
    bits = ParamDef("BITS", "INT32", 0, min=0, max=7, values={1: "A", 2: "B", 4: "C"})
    assert plain.enforces_values and not bits.enforces_values
    store = ParamStore([plain, bits])
    assert store.set("PLAIN", 2).status is SetStatus.NOT_IN_VALUES
    assert store.set("PLAIN", 3).ok
    assert store.set("BITS", 5).ok
    assert store.set("BITS", 8).status is SetStatus.ABOVE_MAX


def test_unchanged_value_does_not_notify(store):
    rec = Recorder()
    store.subscribe(rec)
    assert store.set("NAV_DLL_ACT", 2).ok
    assert rec.calls == []


def test_unsubscribe_and_failing_subscriber(store, caplog):
    rec = Recorder()

    def broken(name, value):
        raise RuntimeError("boom")

    store.subscribe(broken)
    unsubscribe = store.subscribe(rec)
    with caplog.at_level(logging.ERROR, logger="firmware_bridge.params"):
        assert store.set("MPC_XY_VEL_MAX", 10.0).ok
    assert "boom" in caplog.text
    assert rec.calls == [("MPC_XY_VEL_MAX", 10.0)]
    unsubscribe()
    assert store.set("MPC_XY_VEL_MAX", 11.0).ok
    assert rec.calls == [("MPC_XY_VEL_MAX", 10.0)]
    with pytest.raises(KeyError):
        store.subscribe(rec, names=["NO_SUCH_PARAM"])


def test_lookups_of_unknown_names_and_indices(store):
    assert "MPC_THR_HOVER" in store and "NOPE" not in store
    with pytest.raises(KeyError):
        store.get("NOPE")
    with pytest.raises(KeyError):
        store.index_of("NOPE")
    with pytest.raises(IndexError):
        store.definition(store.count)
    with pytest.raises(IndexError):
        store.definition(-1)


def test_snapshot_and_bind(store):
    assert store.snapshot(["MPC_THR_HOVER", "NAV_DLL_ACT"]) == {"MPC_THR_HOVER": 0.59, "NAV_DLL_ACT": 2}
    assert len(store.snapshot()) == store.count

    @dataclass(frozen=True)
    class RateConfig:
        roll_rate_max_rad_s: float
        hover_thrust: float

    mapping = {"roll_rate_max_rad_s": ("MC_ROLLRATE_MAX", DEG), "hover_thrust": "MPC_THR_HOVER"}
    cfg = bind(store, RateConfig, mapping)
    assert cfg.roll_rate_max_rad_s == pytest.approx(math.radians(220.0))
    assert cfg.hover_thrust == 0.59
    assert param_names(mapping) == ("MC_ROLLRATE_MAX", "MPC_THR_HOVER")
    seen = []
    store.subscribe(lambda *_: seen.append(bind(store, RateConfig, mapping)), param_names(mapping))
    store.set("MC_ROLLRATE_MAX", 360.0)
    assert seen[-1].roll_rate_max_rad_s == pytest.approx(2 * math.pi)


# --- persistence ---------------------------------------------------------------------------------
def test_set_persists_and_a_new_store_reads_it(x500_defs, state_file):
    a = ParamStore(x500_defs, state_file)
    assert a.set("MPC_XY_VEL_MAX", 10.1).ok
    assert a.set("COM_RC_IN_MODE", 0).ok
    b = ParamStore(x500_defs, state_file)
    assert b.get("MPC_XY_VEL_MAX") == 10.1
    assert b.get("COM_RC_IN_MODE") == 0
    assert b.items() == a.items()
    lines = state_file.read_text().splitlines()
    assert lines[0].startswith("#")
    assert sorted(lines[1:]) == ["COM_RC_IN_MODE\tINT32\t0", "MPC_XY_VEL_MAX\tREAL32\t10.1"]
    assert [p.name for p in state_file.parent.iterdir()] == [state_file.name]  # no temp left


def test_state_file_holds_only_non_defaults(x500_defs, state_file):
    store = ParamStore(x500_defs, state_file)
    store.set("MPC_THR_HOVER", 0.7)
    store.set("MPC_THR_HOVER", 0.59)
    assert [line for line in state_file.read_text().splitlines() if not line.startswith("#")] == []


def test_saved_values_survive_a_change_of_other_defaults(state_file):
    ParamStore(load_definitions(), state_file).set("RTL_RETURN_ALT", 45.0)
    store = ParamStore(load_definitions(X500_DEFAULTS), state_file)
    assert store.get("RTL_RETURN_ALT") == 45.0
    assert store.get("MPC_THR_HOVER") == 0.59


def test_corrupt_state_file_gives_defaults_and_a_warning(x500_defs, state_file, caplog):
    state_file.parent.mkdir(parents=True)
    state_file.write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff\xfe garbage \x00\x01")
    with caplog.at_level(logging.WARNING, logger="firmware_bridge.params"):
        store = ParamStore(x500_defs, state_file)
    assert store.items() == ParamStore(x500_defs).items()
    assert any(r.levelno == logging.WARNING for r in caplog.records)


def test_bad_lines_are_skipped_and_good_ones_kept(x500_defs, state_file, caplog):
    state_file.parent.mkdir(parents=True)
    state_file.write_text(
        "\n".join(
            [
                "# comment",
                "MPC_XY_VEL_MAX\tREAL32\t9.5",  # good
                "NO_SUCH_PARAM\tINT32\t1",  # unknown name
                "COM_RC_IN_MODE\tREAL32\t1.0",  # type changed
                "MPC_THR_HOVER\tREAL32\t0.95",  # above max
                "NAV_DLL_ACT\tINT32\tfour",  # not a number
                "MPC_LAND_SPEED\tREAL32\tnan",  # not finite
                "just some words",  # not three columns
                "",
            ]
        )
    )
    with caplog.at_level(logging.WARNING, logger="firmware_bridge.params"):
        store = ParamStore(x500_defs, state_file)
    assert store.get("MPC_XY_VEL_MAX") == 9.5
    defaults = ParamStore(x500_defs)
    for name in ("COM_RC_IN_MODE", "MPC_THR_HOVER", "NAV_DLL_ACT", "MPC_LAND_SPEED"):
        assert store.get(name) == defaults.get(name)
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 6


def test_state_file_that_is_a_directory_does_not_crash(x500_defs, tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="firmware_bridge.params"):
        store = ParamStore(x500_defs, tmp_path)
        assert store.get("MPC_THR_HOVER") == 0.59
        assert store.set("MPC_THR_HOVER", 0.5).ok  # save fails, logged; value holds
    assert store.get("MPC_THR_HOVER") == 0.5
    assert caplog.records


# --- MAVLink byte-wise encoding --------------------------------------------------------------------
@pytest.mark.parametrize("value", [0, 1, -1, 4001, 2**31 - 1, -(2**31), 1310988])
def test_int32_bytewise_round_trip(value):
    f = encode_bytewise(value, "INT32")
    assert struct.pack("<f", f) == struct.pack("<i", value)  # the float's bytes are the int's
    assert decode_bytewise(f, "INT32") == value
    assert decode_bytewise_bytes(encode_bytewise_bytes(value, "INT32"), "INT32") == value


def test_int32_is_not_sent_as_its_float_value():
    """docs/qgc.md §4.2: SYS_AUTOSTART 4001 goes out as the float with bit pattern 0x00000FA1."""
    assert encode_bytewise(4001, "INT32") != 4001.0
    assert struct.unpack("<I", struct.pack("<f", encode_bytewise(4001, "INT32")))[0] == 0xFA1
    assert encode_bytewise(4, "INT32") == pytest.approx(5.6e-45, rel=1e-2)  # MAVSDK's wire finding


@pytest.mark.parametrize("value", [0.0, 0.6, -0.13, 60.0, 1e-30, 3.4e38])
def test_real32_bytewise_round_trip(value):
    f32 = struct.unpack("<f", struct.pack("<f", value))[0]
    assert encode_bytewise(value, "REAL32") == f32
    assert decode_bytewise(encode_bytewise(value, "REAL32"), "REAL32") == f32


def test_bytes_helpers_keep_signalling_nan_patterns():
    value = 0x7F800001  # an int whose bytes are a signalling NaN
    raw = encode_bytewise_bytes(value, "INT32")
    assert raw == struct.pack("<i", value)
    assert decode_bytewise_bytes(raw, "INT32") == value


def test_encoding_refuses_what_does_not_fit():
    with pytest.raises(ValueError):
        encode_bytewise(2**31, "INT32")
    with pytest.raises(ValueError):
        encode_bytewise(1.5, "INT32")
    with pytest.raises(ValueError):
        encode_bytewise(1e39, "REAL32")
    with pytest.raises(ValueError):
        encode_bytewise(1, "UINT8")


def test_mav_param_types(store):
    assert (MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32) == (6, 9)
    assert store.definition("SYS_AUTOSTART").mav_param_type == 6
    assert store.definition("MPC_THR_HOVER").mav_param_type == 9
    assert param_type_from_mav(6) == "INT32" and param_type_from_mav(9) == "REAL32"
    with pytest.raises(ValueError):
        param_type_from_mav(5)
