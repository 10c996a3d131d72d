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
