"""`--link-url none`: the parameter gate is skipped with a line saying so, not failed (the README's promise),
and the gates say what they wait for. On the reference loop with the flow sensor dropped, so that the test
stops at the flow gate before anything arms."""
from __future__ import annotations

import json

from harness.hover_harness import Loop, hover_test

import mavsdk  # noqa: F401  a hard dependency: a broken wheel fails these tests, never skips them


def test_link_url_none_skips_the_parameter_gate_and_says_what_the_gates_wait_for(tmp_path, loop_instance):
    with Loop(tmp_path, loop_instance, faults="flow_dropout") as lp:
        rc, out_s, err, out = hover_test(tmp_path, loop_instance, "paper", "--link-url", "none")
        lp.stop()
    d = json.loads(out_s)
    assert rc == 1 and d["status"] == "gate_failed", (d["status"], d["message"])
    gates = {g["gate"]: g for g in d["gates"]}
    p = gates["parameters"]
    assert p["passed"] and p["skipped"] and p["detail"].startswith("skipped: no parameter link (--link-url none)")
    assert "parameters" not in d["message"]
    assert not gates["optical_flow"]["passed"]
    assert "waiting up to 20 s for" in err and "OPTICAL_FLOW_RAD" in err.split("waiting up to 20 s for")[1]
    ev = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    assert [e for e in ev if e["kind"] == "gate_wait"][0]["waiting_for"]
