"""The tail-servo section's identity (`analysis.model_check.servo_sanity`): its id and title, which the report
and the HTML page look it up by, with and without an identification. Written against the survivors of the
mutation run (docs/mutation-testing.md); tests/analysis/test_verdict_servo.py has the verdicts."""
from __future__ import annotations

from tricopter_gcs.analysis import model_check as mc
from tricopter_gcs.analysis.base import section
from tricopter_gcs.io import load_vehicle

V = load_vehicle()


def test_the_servo_section_is_named_servo():
    for fitted in ({"servo_effectiveness": (1.0, 0.1)}, {}):
        ident = mc.Identification(section("identification", "Identification"), fitted)
        s = mc.servo_sanity(ident, {"numbers": {"alpha_error_rad": 0.0}}, V, 0.05)
        assert (s["id"], s["title"]) == ("servo", "Tail-servo sanity")
        assert s["available"] is bool(fitted)


def _servo(e: float, se: float, da: float | None) -> dict:
    ident = mc.Identification(section("identification", "Identification"), {"servo_effectiveness": (e, se)})
    hover = {"numbers": {} if da is None else {"alpha_error_rad": da}}
    return mc.servo_sanity(ident, hover, V, 0.0625)


def test_without_an_identification_the_reason_is_given():
    s = mc.servo_sanity(mc.Identification(section("identification", "Identification"), {}), {}, V, 0.0625)
    assert s["available"] is False and s["numbers"] == {} and s["notes"] == []
    assert s["reason"] == "no yaw excitation or no identification (see Identification)"


def test_every_verdict_line_in_full():
    """The notes the report prints, word for word, for each branch (limit 0.0625 rad)."""
    s = _servo(-0.5, 0.125, 0.125)
    assert s["notes"] == [
        "REVERSED: yaw acceleration follows the servo command with the opposite sign (effectiveness -0.50 +- 0.12)",
        "MIS-TRIMMED: hover tilt differs from the model's by +7.2 deg (+0.125 rad; limit 0.062 rad)"]
    assert s["numbers"] == {"reversed": True, "mis_trimmed": True}
    s = _servo(0.25, 0.125, -0.03125)
    assert s["notes"] == ["the servo shows no clear yaw effect (effectiveness +0.25 +- 0.12)",
                          "trim within 0.062 rad of the model's hover tilt (-0.031 rad)"]
    assert s["numbers"] == {"reversed": False, "mis_trimmed": False}
    s = _servo(1.0, 0.125, None)
    assert s["notes"] == ["servo direction correct (effectiveness +1.00 +- 0.12)"]
    assert s["numbers"] == {"reversed": False, "mis_trimmed": False}


def test_a_hover_section_without_numbers_gives_no_trim_verdict():
    """The hover section did not apply (no numbers at all): the direction is judged, the trim is not."""
    ident = mc.Identification(section("identification", "Identification"), {"servo_effectiveness": (1.0, 0.125)})
    for hover in ({}, {"available": False}):
        s = mc.servo_sanity(ident, hover, V, 0.0625)
        assert s["notes"] == ["servo direction correct (effectiveness +1.00 +- 0.12)"]
        assert s["numbers"] == {"reversed": False, "mis_trimmed": False}
