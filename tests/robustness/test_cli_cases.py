"""The command line on bad input (harness.robustness_cases, issue #27 points 6-11 and more): each case as a
subprocess with --json, so one run checks the exit code, the one stderr line without a traceback, that nothing
was written, and the JSON error object on stdout. benchmarks/robustness.py runs the same table without --json
too, plus the generated and long cases."""
from __future__ import annotations

import pytest

from harness.robustness_cases import CASES, run_case


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input_is_one_line_exit_2_nothing_written(case, shared_data):
    o = run_case(case, as_json=case.has_json)
    if o.skipped:
        pytest.skip(o.skipped)
    assert not o.failures, f"{case.name}: {o.failures}; stderr: {o.stderr}"
