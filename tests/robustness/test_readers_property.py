"""Every input reader, fed generated malformed input (hypothesis): InputError, one line, at most
MESSAGE_BOUND characters, naming the source and the key or line.

The TOML readers get mutations of a valid document (harness.malformed: wrong type, unknown key, table replaced
by a scalar, 5,000-digit integer, array nested 3,000 deep, NaN/inf); the line readers (.params, NSH, CSV) get a
valid file with one line broken; the option parsers (link URLs, scheduler addresses) get generated strings of the
families that must be refused. Each test first checks that the unmutated input reads (so a reader that refuses
everything cannot pass)."""
from __future__ import annotations

import math
import tomllib
from importlib import resources

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from harness.malformed import HUGE_INT, check_message, mutations, to_toml
from harness.paths import GENERATED_PARAMS
from tricopter_gcs.errors import InputError

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _builtin(kind: str, name: str) -> dict:
    return tomllib.loads(resources.files("tricopter_gcs").joinpath(kind, f"{name}.toml").read_text("utf-8"))


def _refused(read, text: str, source: str, names: tuple[str, ...] = ()) -> str:
    with pytest.raises(InputError) as ei:
        read(text, source)
    msg = str(ei.value)
    check_message(msg, source, names)
    return msg


# ------------------------------------------------------------------------------------------- TOML readers
def _options(text: str, source: str):
    from tricopter_gcs.model.schema import parse_toml
    from tricopter_gcs.px4.airframe import options_from_mapping, output_params
    from tricopter_gcs.px4.metadata import check_params

    opts = options_from_mapping(parse_toml(text, source), source)
    check_params(output_params(opts), "1.16")  # what generate checks next (PWM ranges)
    return opts


OPTIONS = {"px4_output": {"airframe_id": 14101, "motor_outputs": [1, 2, 3], "servo_output": 5,
                          "motor_pwm_min_us": 1000, "motor_pwm_max_us": 2000, "motor_pwm_disarmed_us": 1000,
                          "servo_pwm_min_us": 1000, "servo_pwm_max_us": 2000, "servo_pwm_disarmed_us": 1500,
                          "servo_timer_group": 2, "servo_rate_hz": 50, "trim_margin": 1.5, "indoor_flow": True}}


def test_options_base_reads():
    assert _options(to_toml(OPTIONS), "o.toml").indoor_flow is True


@SETTINGS
@given(m=mutations(OPTIONS, whole=frozenset(k for k, v in OPTIONS["px4_output"].items() if type(v) is int)))
def test_options_reader_refuses_malformed(m):
    _refused(_options, to_toml(m.doc), "opts/o.toml", m.names)


def _vehicle(text: str, source: str):
    from tricopter_gcs.model.schema import parse_toml
    from tricopter_gcs.model.vehicle import TricopterParams

    return TricopterParams.from_mapping(parse_toml(text, source), source)


VEHICLE = _builtin("vehicles", "paper")


def test_vehicle_base_reads():
    assert _vehicle(to_toml(VEHICLE), "v.toml").mass_kg > 0


@SETTINGS
@given(m=mutations(VEHICLE))
def test_vehicle_reader_refuses_malformed(m):
    _refused(_vehicle, to_toml(m.doc), "veh/v.toml", m.names)


def _gains(text: str, source: str):
    from tricopter_gcs.control.gains import CascadeGains
    from tricopter_gcs.model.schema import parse_toml

    return CascadeGains.from_mapping(parse_toml(text, source), source)


GAINS = _builtin("gains", "paper")


def test_gains_base_reads():
    assert _gains(to_toml(GAINS), "g.toml").name == "paper"


@SETTINGS
@given(m=mutations(GAINS))
def test_gains_reader_refuses_malformed(m):
    _refused(_gains, to_toml(m.doc), "gains/g.toml", m.names)


def _plan(text: str, source: str):
    from tricopter_gcs.flight.plan import parse_plan

    return parse_plan(text, source)


PLAN = _builtin("plans", "acceptance")
PLAN["plan"] = {k: v for k, v in PLAN["plan"].items() if k != "params_file"}  # no file to find


def test_plan_base_reads():
    assert _plan(to_toml(PLAN), "p.toml").name == "acceptance"


@SETTINGS
@given(m=mutations(PLAN, whole=frozenset({"min_flow_quality"})))
def test_plan_reader_refuses_malformed(m):
    _refused(_plan, to_toml(m.doc), "plans/p.toml", m.names)


def _thresholds(text: str, source: str):
    import os
    import tempfile

    from tricopter_gcs.analysis.report import load_thresholds

    fd, path = tempfile.mkstemp(suffix=".toml")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        try:
            return load_thresholds(path)
        except InputError as exc:  # the message names the temporary path: name the test's source instead
            raise InputError(str(exc).replace(path, source)) from None
    finally:
        os.unlink(path)


THRESHOLDS = tomllib.loads(resources.files("tricopter_gcs.analysis").joinpath("thresholds.toml").read_text("utf-8"))


def test_thresholds_base_reads():
    assert _thresholds(to_toml(THRESHOLDS), "t.toml") == THRESHOLDS


@SETTINGS
@given(m=mutations(THRESHOLDS))
def test_thresholds_reader_refuses_malformed(m):
    _refused(_thresholds, to_toml(m.doc), "thr/t.toml", m.names)


@SETTINGS
@given(depth=st.integers(1100, 6000), opener=st.sampled_from(["[", "{a = "]))
def test_toml_nested_deep_is_one_line(depth, opener):
    from tricopter_gcs.model.schema import parse_toml

    closer = "]" if opener == "[" else "}"
    text = "a = " + opener * depth + "1" + closer * depth + "\n"
    msg = _refused(parse_toml, text, "deep.toml")
    assert "TOML" in msg


# ------------------------------------------------------------------------------------------- line readers
GEN_LINES = GENERATED_PARAMS.read_text("utf-8").splitlines()
_ROWS = [i for i, ln in enumerate(GEN_LINES) if ln and not ln.startswith("#")]


def _qgc(text: str, source: str):
    from tricopter_gcs.px4.param_file import parse_qgc_params

    return parse_qgc_params(text, source)


def test_qgc_base_reads():
    assert len(_qgc("\n".join(GEN_LINES), "g.params")[0]) == len(_ROWS)


_bad_cell = st.one_of(st.just(HUGE_INT), st.just("-" + HUGE_INT), st.just("1e999"), st.just("nan"), st.just("inf"),
                      st.text(alphabet="abcxyz!?", min_size=1, max_size=20), st.just("y" * 200_000),
                      st.just("1.5.5"), st.just(""))


@st.composite
def _broken_qgc(draw):
    i = draw(st.sampled_from(_ROWS))
    cols = GEN_LINES[i].split("\t")
    how = draw(st.sampled_from(["value", "sys", "comp", "type", "name", "columns", "duplicate"]))
    if how == "value":
        if cols[4] == "9":  # REAL32: any token that is not a finite float32
            cols[3] = draw(st.sampled_from(["1e999", "nan", "inf", "y" * 200_000, "abc", HUGE_INT + ".0"]))
        else:
            cols[3] = draw(_bad_cell.filter(lambda c: c.strip() != ""))
    elif how in ("sys", "comp"):
        cols[0 if how == "sys" else 1] = draw(st.sampled_from([HUGE_INT, "-1", "256", "x", "1.5"]))
    elif how == "type":
        cols[4] = draw(st.sampled_from([HUGE_INT, "7", "x", "", "-6"]))
    elif how == "name":
        cols[2] = draw(st.sampled_from(["A" * 17, "BAD-NAME", "", "N" * 100_000, "1\x00X"]))
    elif how == "columns":
        cols = cols + draw(st.lists(st.just("x"), min_size=1, max_size=3)) if draw(st.booleans()) else cols[:3]
    lines = list(GEN_LINES)
    lines[i] = "\t".join(cols)
    if how == "duplicate":
        lines.append(GEN_LINES[i])
        return "\n".join(lines), len(lines)
    return "\n".join(lines), i + 1


@SETTINGS
@given(case=_broken_qgc())
def test_qgc_reader_refuses_malformed(case):
    text, line = case
    msg = _refused(_qgc, text, "p/g.params")
    assert f"p/g.params:{line}:" in msg


def _nsh(text: str, source: str):
    from tricopter_gcs.px4.param_file import parse_nsh

    return parse_nsh(text, source)


NSH = ["param set CA_AIRFRAME 8", "param set MC_ROLLRATE_P 0.15", "param set-default MPC_THR_HOVER 0.42"]


def test_nsh_base_reads():
    assert len(_nsh("\n".join(NSH), "a.nsh").params) == 3


@SETTINGS
@given(i=st.integers(0, len(NSH) - 1),
       bad=st.one_of(st.just("param set CA_AIRFRAME " + HUGE_INT), st.just("param set MC_ROLLRATE_P 1e999"),
                     st.just("param set MC_ROLLRATE_P nan"), st.just("param set X"),
                     st.just("param set BAD-NAME 1"), st.just("param show X" + "y" * 200_000),
                     st.just("param set " + "N" * 100_000 + " 1"), st.just("param set X 1 2 3")))
def test_nsh_reader_refuses_malformed(i, bad):
    lines = list(NSH)
    lines[i] = bad
    msg = _refused(_nsh, "\n".join(lines), "n/a.nsh")
    assert f"n/a.nsh:{i + 1}:" in msg


def _csv(text: str, source: str):
    from tricopter_gcs.model.thrust_fit import fit_thrust, parse_thrust_csv

    fit = fit_thrust(parse_thrust_csv(text, source))
    assert math.isfinite(fit.kt_n_per_rad2_s2) and math.isfinite(fit.kd_nm_per_rad2_s2)
    return fit


CSV = ["speed_rad_s,thrust_n,torque_nm"] + [f"{w},{1e-5 * w * w:.6g},{1e-7 * w * w:.6g}" for w in range(100, 1100, 100)]


def test_csv_base_reads():
    assert _csv("\n".join(CSV), "c.csv").kt_n_per_rad2_s2 == pytest.approx(1e-5, rel=1e-6)


@SETTINGS
@given(row=st.integers(1, len(CSV) - 1), col=st.integers(0, 2),
       bad=st.one_of(st.just("1e308"), st.just("-1e308"), st.just(HUGE_INT), st.just("nan"), st.just("inf"),
                     st.text(alphabet="abc;x", min_size=1, max_size=10), st.just("z" * 200_000),
                     st.floats(1e5 + 1, 1e300)))
def test_csv_reader_refuses_malformed(row, col, bad):
    lines = list(CSV)
    cells = lines[row].split(",")
    cells[col] = str(bad)
    lines[row] = ",".join(cells)
    msg = _refused(_csv, "\n".join(lines), "stand/c.csv")
    assert f"line {row + 1}" in msg


# ------------------------------------------------------------------------------------- option parsers
@SETTINGS
@given(url=st.one_of(
    st.builds(lambda d, b: f"serial:/dev/tty{d}:{b}", st.from_regex(r"[A-Z]{1,4}[0-9]", fullmatch=True),
              st.text(alphabet="abcxyz.-", min_size=1, max_size=12)),
    st.builds(lambda k, p: f"{k}:127.0.0.1:{p}", st.sampled_from(["udpin", "udpout", "tcp"]),
              st.one_of(st.just(HUGE_INT), st.integers(65536, 10**30).map(str), st.text(alphabet="abc-", min_size=1))),
    st.builds(lambda k, h: f"{k}:{h}:14550", st.sampled_from(["udpin", "udpout", "tcp"]),
              st.one_of(st.just("h" * 100_000), st.text(alphabet=" \t;!/", min_size=1, max_size=5).map(lambda s: "a" + s))),
    st.builds(lambda k: f"{k}:x", st.text(alphabet="qwrvb", min_size=1, max_size=8)),
    st.builds(lambda v: f"udpout:127.0.0.1:5?local_port={v}", st.one_of(st.just(HUGE_INT), st.just("0"), st.just("x")))))
def test_link_url_refuses_malformed(url):
    from tricopter_gcs.link.url import parse_url

    with pytest.raises(InputError) as ei:
        parse_url(url)
    check_message(str(ei.value), "--url")


@SETTINGS
@given(value=st.one_of(st.text(alphabet="abcdefgh", min_size=1, max_size=20),
                       st.builds(lambda n: f"local:{n}", st.one_of(st.just(HUGE_INT), st.just("0"), st.just("-1"),
                                                                    st.text(alphabet="ab", min_size=1))),
                       st.builds(lambda p: f"tcp://host:{p}", st.one_of(st.just("0"), st.just("99999"), st.just("x"))),
                       st.just("s" * 100_000)))
def test_scheduler_refuses_malformed(value):
    from tricopter_gcs.parallel import parse_scheduler

    with pytest.raises(InputError) as ei:
        parse_scheduler(value)
    check_message(str(ei.value), "--scheduler")
