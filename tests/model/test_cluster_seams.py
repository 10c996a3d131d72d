"""The executor seam (tricopter_gcs/parallel.py) and per-run seeding, without a long-lived cluster (issue 12)."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tricopter_gcs.cli.main import main
from tricopter_gcs.io import load_gains, load_vehicle
from tricopter_gcs.parallel import describe, map_chunks, parse_scheduler
from tricopter_gcs.sim.monte_carlo import N_DRAWS, monte_carlo, run_draws
from tricopter_gcs.sim.scenario import PAPER_SCENARIO
from harness.paths import REPO

SHORT = replace(PAPER_SCENARIO, duration_s=15.0)


def test_each_run_draws_its_numbers_of_the_batch_stream():
    # the stream the batch has always used: N_DRAWS blocks of `runs` uniforms from default_rng(seed)
    runs, seed = 97, 5
    rng = np.random.default_rng(seed)
    batch = np.stack([rng.uniform(-1.0, 1.0, runs) for _ in range(N_DRAWS)])
    assert np.array_equal(run_draws(runs, seed, range(runs)), batch)
    for idx in (range(40, 61), [3], [96, 0, 1, 2, 50]):  # a chunk, one run, scattered runs out of order
        assert np.array_equal(run_draws(runs, seed, idx), batch[:, list(idx)])
    assert not np.array_equal(run_draws(runs, seed + 1, range(runs)), batch)
    with pytest.raises(ValueError, match=r"\[0, 97\)"):
        run_draws(runs, seed, [97])


def test_monte_carlo_results_do_not_depend_on_the_chunking():
    v, g = load_vehicle(), load_gains("tuned")
    a = monte_carlo(v, g, 6, seed=9, chunk=1, scenario=SHORT)
    b = monte_carlo(v, g, 6, seed=9, chunk=4, scenario=SHORT)
    assert np.all(np.isfinite(a.settling_time_s["x"])) and np.ptp(a.settling_time_s["x"]) > 0
    for k in a.settling_time_s:
        assert np.array_equal(a.settling_time_s[k], b.settling_time_s[k], equal_nan=True)
    assert np.array_equal(a.max_abs_torque_nm, b.max_abs_torque_nm) and np.array_equal(a.status, b.status)


def test_map_chunks_here_keeps_order_and_says_where():
    seen = []
    res = map_chunks(abs, range(-5, 6), 3, progress=seen.append)
    assert res.results == [5, 4, 3, 2, 1, 0, 1, 2, 3, 4, 5]
    assert seen == [3, 3, 3, 2]
    assert res.info["scheduler"] is None and res.info["tasks"] == 4 and res.info["tasks_retried"] == 0
    assert describe(res.info) == "ran on this machine (4 chunks, in this process)"
    batched = map_chunks(sum, range(10), 4, batched=True)
    assert batched.results == [0 + 1 + 2 + 3, 4 + 5 + 6 + 7, 8 + 9]


@pytest.mark.parametrize("value", ["local", "local:0", "local:-1", "local:two", "tcp://a b:1", "tcp://host:port"])
def test_bad_scheduler_is_a_one_line_error(value, tmp_path, capsys):
    assert main(["simulate", "--monte-carlo", "2", "--scheduler", value, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--scheduler {value!r}" in err and not (tmp_path / "o").exists()
    assert parse_scheduler(None) == ("here", None) and parse_scheduler("local:3") == ("local", 3)
    assert parse_scheduler("tcp://10.1.2.3:8786") == ("address", "tcp://10.1.2.3:8786")


def _py(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=REPO)


def test_without_scheduler_dask_is_not_imported(tmp_path):
    r = _py("import sys\nfrom tricopter_gcs.cli.main import main\n"
            f"rc = main(['simulate', '--monte-carlo', '3', '--duration', '5', '--out', {str(tmp_path)!r}, '--json'])\n"
            "print(rc, sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "0 []"


def test_scheduler_without_dask_installed_says_how_to_install(tmp_path):
    # an install without the cluster extra: importing distributed fails
    r = _py("import sys\nsys.modules['distributed'] = None\nfrom tricopter_gcs.cli.main import main\n"
            f"sys.exit(main(['simulate', '--monte-carlo', '3', '--scheduler', 'local:2', '--out', {str(tmp_path)!r}]))")
    assert r.returncode == 2, r.stderr
    assert r.stderr == ("tricopter-gcs: error: --scheduler local:2: Dask is not installed; "
                        "pip install 'tricopter-gcs[cluster]'\n")


def test_unreachable_scheduler_is_a_link_error(tmp_path):
    import socket

    pytest.importorskip("distributed", reason="the cluster extra is not installed")
    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    r = subprocess.run([sys.executable, "-m", "tricopter_gcs.cli", "simulate", "--monte-carlo", "2", "--scheduler",
                        f"tcp://127.0.0.1:{port}", "--out", str(tmp_path)], capture_output=True, text=True,
                       timeout=120, cwd=REPO)
    assert r.returncode == 3
    assert r.stderr.startswith(f"tricopter-gcs: error: --scheduler tcp://127.0.0.1:{port}: cannot reach the Dask "
                               "scheduler") and r.stderr.count("\n") == 1


def test_local_cluster_of_two_workers_gives_the_local_results(tmp_path, capsys):
    pytest.importorskip("distributed", reason="the cluster extra is not installed")
    args = ["simulate", "--gains", "tuned", "--monte-carlo", "8", "--seed", "4", "--chunk", "2", "--duration", "15"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    here = capsys.readouterr().out
    there = subprocess.run([sys.executable, "-m", "tricopter_gcs.cli", *args, "--out", str(tmp_path / "b"),
                            "--scheduler", "local:2"], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert there.returncode == 0, there.stderr
    m = re.search(r"^ran on (tcp://127\.0\.0\.1:\d+) \(local:2\): 2 workers ran 4 tasks \(tcp://127\.0\.0\.1:\d+ \d, "
                  r"tcp://127\.0\.0\.1:\d+ \d\); none retried$", there.stdout, re.M)
    assert m, there.stdout
    # the same table, line for line (the first line holds the wall time, the last the output folder)
    assert here.splitlines()[1:-1] == [ln for ln in there.stdout.splitlines()[1:-1] if ln != m.group(0)]
    a = json.loads((tmp_path / "a" / "monte_carlo_tuned.json").read_text())
    b = json.loads((tmp_path / "b" / "monte_carlo_tuned.json").read_text())
    assert b.pop("ran_on")["workers_at_start"] == 2 and "ran_on" not in a
    for d in (a, b):
        d.pop("wall_time_s"), d.pop("runs_per_s")
    assert a == b and a["runs"] == 8


def test_a_chunk_that_kills_every_worker_it_runs_on_is_a_link_error():
    dask = pytest.importorskip("dask", reason="the cluster extra is not installed")
    from tricopter_gcs.errors import LinkError

    # os._exit(3) ends the worker process that runs it; with no failure allowed, Dask gives up at the first death
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        with pytest.raises(LinkError, match="Dask gave up on a chunk after the workers running it died"):
            map_chunks(os._exit, [3], 1, scheduler="local:1")
