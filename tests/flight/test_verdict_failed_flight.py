"""A flight that is expected to fail: the reference vehicle flies a short hover completely (take-off, hold,
land, no abort), but the plan asks for a motor headroom it cannot have (>= 0.9: every motor below 10 % while
hovering). The verdict must be ``failed``, exit code 1, with the failing criterion named in the results and
in the message; a criterion failure must never come out as ``passed`` or as an abort."""
from __future__ import annotations

import json

from harness.hover_harness import DATA, Loop, hover_test, landed_and_disarmed_in_truth

import mavsdk  # noqa: F401  a hard dependency: a broken wheel fails this test, never skips it

SHORT = DATA / "hover_short.toml"


def _unmeetable_plan(tmp_path):
    text = SHORT.read_text()
    assert "duration_s = 12" in text and "[[segment]]" in text
    # a shorter hold (6 s; statistics after settle_s = 3 s) and one criterion nobody can meet in a hover
    text = text.replace("duration_s = 12", "duration_s = 6")
    text = text.replace("[[segment]]", "[criteria]\nmotor_headroom_min = 0.9\n\n[[segment]]", 1)
    p = tmp_path / "headroom.toml"
    p.write_text(text)
    return p


def test_completed_flight_with_an_unmet_criterion_fails_with_exit_1(tmp_path, loop_instance):
    inst = loop_instance
    plan = _unmeetable_plan(tmp_path)
    with Loop(tmp_path, inst) as lp:
        # the link URL given explicitly (the last --link-url wins): the reference vehicle answers on 18570+N
        rc, out_s, err, out = hover_test(tmp_path, inst, plan, "--no-plots", "--link-url",
                                         f"udpout:127.0.0.1:{18570 + inst}")
        lp.stop()
        gt = lp.ground_truth()
    d = json.loads(out_s)
    assert rc == 1, (d.get("abort"), d.get("message"), err[-2000:])
    assert d["status"] == "failed" and d["exit_code"] == 1, d["message"]
    # the flight itself was complete: gates passed, no abort, every segment flown, landed and disarmed
    assert all(g["passed"] for g in d["gates"]), d["gates"]
    assert d["abort"] is None
    assert [s["segment"] for s in d["segments"]] == ["1:takeoff", "2:hold", "3:land"]
    assert all(s["completed"] for s in d["segments"])
    assert d["landed_and_disarmed"] is True and landed_and_disarmed_in_truth(gt)
    # the failing criterion is named, with its value below the threshold (op >=)
    crit = {(c["segment"], c["name"]): c for c in d["criteria"]}
    head = crit[("2:hold", "motor_headroom")]
    assert head["op"] == ">=" and head["threshold"] == 0.9 and head["verdict"] == "fail", head
    assert head["value"] is not None and 0.0 < head["value"] < 0.9, head
    failed = [c for c in d["criteria"] if c["verdict"] == "fail"]
    assert d["n_passed"] == d["n_criteria"] - len(failed) and d["n_criteria"] == len(d["criteria"]) > 0
    assert "2:hold motor_headroom" in d["message"], d["message"]
    assert d["message"].startswith(f"{len(failed)} of {len(d['criteria'])} criteria failed"), d["message"]
    # the written bundle says the same
    saved = json.loads((out / "results.json").read_text())
    assert saved["status"] == "failed" and saved["exit_code"] == 1
    assert "failed (exit 1)" in (out / "summary.md").read_text().splitlines()[0]
