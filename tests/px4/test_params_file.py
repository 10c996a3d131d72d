"""QGC .params and PX4 NSH text formats: real QGC files, header variants, strict rejection with line numbers."""
from __future__ import annotations

import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tricopter_gcs.errors import InputError
from tricopter_gcs.px4.param_file import (
    QgcHeader, format_float32, format_qgc_params, parse_nsh, parse_param_text, parse_qgc_params,
)
from tricopter_gcs.px4.params import PX4Param, ParamSet, ParamType

I, F = ParamType.INT32, ParamType.REAL32


def _bits(x: float) -> bytes:
    return struct.pack("<f", x)


def test_real_qgc_mocklink_file(shared_data):
    path = shared_data / "params" / "qgc_PX4MockLink_px4-1.7.2dev_hexa.params"
    ps, h = parse_qgc_params(path.read_text("utf-8"), str(path))
    assert len(ps) == 731  # component 1 rows
    assert (h.stack, h.vehicle_type, h.version, h.git_revision) == ("PX4 Pro", "Multi-Rotor", "1.7.2 dev",
                                                                     "1cd0ca9c6cdded48")
    assert sorted(h.other_components) == [2, 3]
    assert "COMP_2_PARAM" in h.other_components[2] and "COMP_2_PARAM" not in ps
    assert ps["BAT1_N_CELLS"] == PX4Param("BAT1_N_CELLS", 3, I)
    assert ps["BAT1_A_PER_V"].value == struct.unpack("<f", _bits(15.391030311584472656))[0]
    n_int = sum(1 for p in ps.values() if p.type is I)
    assert 0 < n_int < len(ps)
    # negative and large INT32 values read exactly
    assert any(p.type is I and p.value < 0 for p in ps.values())


def test_real_qgc_old_header_variant(shared_data):
    path = shared_data / "params" / "qgc_PX4_V1.4.OfflineEditing.params"
    text = path.read_text("utf-8")
    assert "# MAV ID  COMPONENT ID  PARAM NAME  VALUE (FLOAT)" in text
    ps, h = parse_qgc_params(text, str(path))
    assert len(ps) == 301 and h.vehicle_id == 1 and h.version is None
    assert ps["ATT_VIBE_THRESH"].value == struct.unpack("<f", _bits(0.2))[0]


@pytest.mark.parametrize("name", ["qgc_PX4MockLink_px4-1.7.2dev_hexa.params", "qgc_PX4_V1.4.OfflineEditing.params"])
def test_real_files_round_trip_through_our_writer(shared_data, name):
    text = (shared_data / "params" / name).read_text("utf-8")
    ps, h = parse_qgc_params(text, name)
    out = format_qgc_params(ps, h)
    ps2, h2 = parse_qgc_params(out, "rewritten")
    assert ps2 == ps and dict(h2.other_components) == dict(h.other_components)
    assert format_qgc_params(ps2, h2) == out  # stable: files diff cleanly


def test_crlf_and_utf8_bom_and_utf8_header(shared_data):
    text = (shared_data / "params" / "qgc_PX4MockLink_px4-1.7.2dev_hexa.params").read_text("utf-8")
    variant = "\ufeff" + text.replace("# Vehicle: Multi-Rotor", "# Vehicle: Multi-Rotor – Tricoptère").replace(
        "\n", "\r\n")
    ps, h = parse_qgc_params(variant, "crlf.params")
    ps0, _ = parse_qgc_params(text, "lf.params")
    assert ps == ps0 and h.vehicle_type == "Multi-Rotor – Tricoptère"


def test_writer_format():
    ps = ParamSet([PX4Param("SYS_AUTOSTART", 14001, I), PX4Param("MC_ROLLRATE_P", 0.17, F),
                   PX4Param("CA_ROTOR_COUNT", 3, I), PX4Param("BIG", -1, I), PX4Param("ONE", 1.0, F)])
    h = QgcHeader(vehicle_id=1, component_id=1, stack="PX4 Pro", vehicle_type="Multi-Rotor", version="1.16.0 official",
                  git_revision="abc")
    text = format_qgc_params(ps, h)
    lines = text.splitlines()
    assert lines[0] == "# Onboard parameters for Vehicle 1"
    assert "# Version: 1.16.0 official" in lines and lines[7] == "# Vehicle-Id Component-Id Name Value Type"
    rows = [ln.split("\t") for ln in lines[8:]]
    assert all(len(r) == 5 for r in rows)
    assert [r[2] for r in rows] == sorted(r[2] for r in rows)
    assert dict((r[2], (r[3], r[4])) for r in rows) == {
        "BIG": ("-1", "6"), "CA_ROTOR_COUNT": ("3", "6"), "MC_ROLLRATE_P": ("0.17", "9"), "ONE": ("1.0", "9"),
        "SYS_AUTOSTART": ("14001", "6")}


@given(st.floats(width=32, allow_nan=False, allow_infinity=False))
def test_shortest_float32_decimal_round_trips(x):
    s = format_float32(x)
    assert _bits(float(s)) == _bits(x)
    # shortest: no decimal with one significant digit less reads back as the same float32
    digits = len(s.lower().split("e")[0].replace("-", "").replace(".", "").lstrip("0").rstrip("0")) or 1
    if digits > 1:
        shorter = f"{x:.{digits - 2}e}"
        assert _bits(float(shorter)) != _bits(x)


@pytest.mark.parametrize("row, msg", [
    ("1\t1\tMC_ROLL_P\t6.5", "expected 5 TAB-separated columns"),
    ("1\t1\tMC_ROLL_P\t6.5\t9\t0", "expected 5 TAB-separated columns"),
    ("1 1 MC_ROLL_P 6.5 9", "expected 5 TAB-separated columns"),
    ("1\t1\tMC_ROLL_P\t6.5\t4", "unknown type code '4'"),
    ("1\t1\tMC_ROLL_P\tnan\t9", "not a finite number"),
    ("1\t1\tMC_ROLL_P\tinf\t9", "not a finite number"),
    ("1\t1\tMC_ROLL_P\t1e39\t9", "outside the float32 range"),
    ("1\t1\tSYS_AUTOSTART\t3.0\t6", "is not an integer"),
    ("1\t1\tSYS_AUTOSTART\t2147483648\t6", "outside"),
    ("1\t1\tSYS AUTOSTART\t1\t6", "invalid parameter name"),
    ("1\t1\tMC_ROLLRATE_P\t0.15\t9", "duplicate parameter MC_ROLLRATE_P (first on line 9)"),
    ("x\t1\tMC_ROLL_P\t6.5\t9", "must be integers"),
    ("2\t1\tMC_ROLL_P\t6.5\t9", "rows for vehicle 2 after rows for vehicle 1"),
])
def test_malformed_rows_rejected_with_line_number(row, msg):
    head = "# Onboard parameters for Vehicle 1\n#\n# Stack: PX4 Pro\n# Vehicle: Multi-Rotor\n# Version: 1.16.0\n" \
           "# Git Revision: x\n#\n# Vehicle-Id Component-Id Name Value Type\n"
    text = head + "1\t1\tMC_ROLLRATE_P\t0.15\t9\n1\t1\tSYS_AUTOSTART\t14001\t6\n" + row + "\n"
    with pytest.raises(InputError) as ei:
        parse_qgc_params(text, "bad.params")
    assert str(ei.value).startswith("bad.params:11: ")
    assert msg in str(ei.value)


def test_empty_file_rejected():
    with pytest.raises(InputError, match="no parameter rows"):
        parse_qgc_params("# only a header\n", "empty.params")


def test_nsh_script_real_airframe(shared_data):
    path = shared_data / "mixers" / "tricopter" / "airframes" / "v1.14.0" / "14001_generic_mc_with_tilt"
    s = parse_nsh(path.read_text("utf-8"), str(path))
    p = s.params
    assert p["CA_AIRFRAME"] == PX4Param("CA_AIRFRAME", 8, I)
    assert p["CA_ROTOR_COUNT"].value == 3 and p["CA_ROTOR2_TILT"].value == 1
    assert p["CA_SV_TL0_MAXA"] == PX4Param("CA_SV_TL0_MAXA", 45.0, F)
    assert p["CA_ROTOR1_PY"].value == struct.unpack("<f", _bits(-0.43))[0]
    assert "CA_ROTOR_COUNT" in s.defaults_only and s.ignored  # the '. ${R}etc/init.d/rc.mc_defaults' line


def test_nsh_forms_and_errors():
    s = parse_nsh("# comment\nparam set SYS_AUTOSTART 14001\nparam set-default -s MC_ROLL_P 6.5\n"
                  "param set EKF2_OF_CTRL 1 fail\nset VEHICLE_TYPE mc\n", "x.sh")
    assert dict((n, p.value) for n, p in s.params.items()) == {"SYS_AUTOSTART": 14001, "MC_ROLL_P": 6.5,
                                                               "EKF2_OF_CTRL": 1}
    assert s.defaults_only == {"MC_ROLL_P"} and s.ignored == (5,)
    for bad, msg in [("param set MC_ROLL_P\n", "x.sh:1: expected"), ("param set MC_ROLL_P abc\n", "x.sh:1:"),
                     ("param set A 1\nparam set A 2\n", "x.sh:2: duplicate"), ("param show\n", "x.sh:1: unsupported"),
                     ("param set MC_ROLL_P nan\n", "x.sh:1:")]:
        with pytest.raises(InputError, match=msg):
            parse_nsh(bad, "x.sh")


def test_format_detection():
    ps, h = parse_param_text("param set SYS_AUTOSTART 14001\n", "a.sh")
    assert h is None and ps["SYS_AUTOSTART"].value == 14001
    ps, h = parse_param_text("1\t1\tSYS_AUTOSTART\t14001\t6\n", "a.params")
    assert h is not None and ps["SYS_AUTOSTART"].value == 14001
