"""Issue 12: the batch form of `report` runs on a Dask cluster through the same seam as Monte Carlo
(`--scheduler local:N`): the same reports, one per log, as on this machine's cores, and it says where."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from harness.paths import ULOG

pytest.importorskip("distributed", reason="the cluster extra (tricopter-gcs[cluster]) is not installed")
DATA = ULOG
LOGS = ["pyulog_sample.ulg", "pyulog_sample_log_small.ulg", "roboto_test_v1.12.3_fmuv5.ulg"]


def _report(tmp: Path, name: str, *extra: str) -> dict:
    out = tmp / name
    r = subprocess.run([sys.executable, "-m", "tricopter_gcs.cli", "report", *[str(DATA / l) for l in LOGS],
                        "--out", str(out), "--json", *extra], capture_output=True, text=True, timeout=600)
    assert r.returncode in (0, 1), r.stderr[-2000:]
    d = json.loads(r.stdout)
    d["stderr"] = r.stderr
    return d


@pytest.mark.skipif(not DATA.is_dir(), reason=f"no shared ULogs at {DATA}")
def test_batch_report_on_a_local_dask_cluster_equals_the_local_batch(tmp_path):
    here = _report(tmp_path, "here")
    dask = _report(tmp_path, "dask", "--scheduler", "local:2")
    assert here["ran_on"] is None and dask["ran_on"]["scheduler"] is not None
    assert sum(dask["ran_on"]["workers"].values()) == len(LOGS)  # one task per log, on the workers
    assert [Path(l["path"]).name for l in dask["logs"]] == LOGS  # input order
    for a, b in zip(here["logs"], dask["logs"]):
        assert (a["exit_code"], a["error"]) == (b["exit_code"], b["error"])
        assert json.dumps(a["summary"], sort_keys=True) == json.dumps(b["summary"], sort_keys=True)
    assert (tmp_path / "dask" / "index.html").is_file() and "ran on" in dask["stderr"]
