"""`--scheduler`: Monte Carlo and tuning on a real Dask cluster on loopback (issue 12).

A real `dask scheduler` and two `dask worker` processes (the venv's own commands, subprocesses, 127.0.0.1 only)
serve every test of this module; the last test kills one worker mid-run. Results must be identical, run for run,
to the same work done in this process, and a lost worker must lose no run.
"""
from __future__ import annotations

import fcntl
import json
import os
import pty
import re
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed", reason="the cluster extra is not installed (pip install -e '.[dev]')")

from tricopter_gcs.io import builtin_path, load_gains, load_vehicle  # noqa: E402
from tricopter_gcs.parallel import Executor, lean_environment, map_chunks  # noqa: E402
from tricopter_gcs.sim.monte_carlo import monte_carlo  # noqa: E402
from tricopter_gcs.sim.scenario import PAPER_SCENARIO  # noqa: E402
from harness.paths import REPO

DASK = str(Path(sys.executable).with_name("dask"))
START_TIMEOUT_S = 90.0
#: the runs fly 15 s of the paper scenario (every loop settles by then), to keep the module's CI time small
SHORT = ["--duration", "15"]


def _wait(pred, timeout_s, what):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        v = pred()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")


def _start(args, log: Path) -> subprocess.Popen:
    # own session: a kill of the process group takes the worker's nanny and its worker process together;
    # the settings the README recommends for workers (no 10 ms stack sampling, calmer monitors)
    return subprocess.Popen([DASK, *args], stdout=log.open("wb"), stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            start_new_session=True, cwd=REPO, env={**os.environ, **lean_environment()})


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        try:
            os.killpg(p.pid, signal.SIGTERM)
            p.wait(timeout=10)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait(timeout=10)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    if not Path(DASK).exists():
        pytest.skip(f"no `dask` command beside {sys.executable}")
    d = tmp_path_factory.mktemp("dask")
    sched_file = d / "scheduler.json"
    # every port on loopback and free (port 0), the HTTP endpoints too (Dask's default would be 0.0.0.0 / 8787)
    procs = [_start(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--dashboard-address",
                     "127.0.0.1:0",
                     "--scheduler-file", str(sched_file)], d / "scheduler.log")]
    try:
        address = _wait(lambda: sched_file.exists() and json.loads(sched_file.read_text() or "{}").get("address"),
                        START_TIMEOUT_S, "the scheduler file")
        assert address.startswith("tcp://127.0.0.1:")
        workers = {}
        for name in ("keeper", "victim"):
            workers[name] = _start(["worker", address, "--name", name, "--nthreads", "1", "--nworkers", "1",
                                    "--host", "127.0.0.1", "--no-dashboard", "--dashboard-address", "127.0.0.1:0",
                                    "--death-timeout", "60"],
                                   d / f"worker-{name}.log")
            procs.append(workers[name])
        client = distributed.Client(address, timeout=30)
        try:
            client.wait_for_workers(2, timeout=START_TIMEOUT_S)
            by_name = {w["name"]: a for a, w in client.scheduler_info(n_workers=-1)["workers"].items()}
            yield {"address": address, "client": client, "procs": workers, "addresses": by_name, "logs": d}
        finally:
            client.close()
    finally:
        for p in reversed(procs):
            _stop(p)


def test_monte_carlo_on_two_workers_equals_this_process_run_for_run(cluster):
    v, g = load_vehicle(), load_gains("tuned")
    sc = replace(PAPER_SCENARIO, duration_s=15.0)
    here = monte_carlo(v, g, 40, seed=11, chunk=10, scenario=sc)
    with Executor(cluster["address"]) as ex:
        there = monte_carlo(v, g, 40, seed=11, chunk=7, scenario=sc, map_chunks=ex.map_chunks)
        info = ex.info()
    for k in ("x", "z", "attitude"):
        # (one vehicle of this seed is slow in z: it settles only after 33.8 s, NaN in 15 s)
        assert np.sum(np.isfinite(here.settling_time_s[k])) >= 39, k
        assert np.array_equal(here.settling_time_s[k], there.settling_time_s[k], equal_nan=True), k
    assert np.array_equal(here.max_abs_torque_nm, there.max_abs_torque_nm)
    assert np.array_equal(here.status, there.status)
    # both workers ran chunks (so runs computed in different processes agree), 6 tasks of <= 7 runs
    assert info["scheduler"] == cluster["address"] and info["tasks"] == 6
    assert set(info["workers"]) == set(cluster["addresses"].values())
    assert sum(info["workers"].values()) == 6 and info["tasks_retried"] == 0 and info["workers_lost"] == []


def test_map_chunks_keeps_item_order_on_the_cluster(cluster):
    # a per-item function from the standard library, 23 items in chunks of 4
    res = map_chunks(abs, list(range(-11, 12)), 4, scheduler=cluster["address"])
    assert res.results == [abs(i) for i in range(-11, 12)]
    assert res.info["tasks"] == 6 and sum(res.info["workers"].values()) == 6


def test_tune_on_the_cluster_writes_the_committed_gain_file(cluster, tmp_path):
    out = tmp_path / "tuned.toml"
    r = subprocess.run([sys.executable, "-m", "tricopter_gcs.cli", "tune", "-o", str(out), "--json",
                        "--scheduler", cluster["address"]], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert out.read_text() == builtin_path("gains", "tuned").read_text()
    d = json.loads(r.stdout)
    assert d["candidates_tried"] == 144 and d["ran_on"]["scheduler"] == cluster["address"]
    assert d["ran_on"]["tasks"] == 14 + 1  # 140 in chunks of 10, then the 4 altitude bandwidths


def _drain(fd: int, sink: list) -> None:
    while True:
        try:
            b = os.read(fd, 4096)
        except OSError:  # EIO: the child closed the terminal
            return
        if not b:
            return
        sink.append(b)


def test_200_runs_lose_nothing_when_a_worker_dies_mid_run(cluster, tmp_path):
    """Must stay the module's last test: it kills a worker."""
    common = ["simulate", "--gains", "tuned", "--monte-carlo", "200", "--seed", "2", "--json", *SHORT]
    local = subprocess.run([sys.executable, "-m", "tricopter_gcs.cli", *common, "--out", str(tmp_path / "here")],
                           capture_output=True, text=True, timeout=300, cwd=REPO)
    assert local.returncode == 0, local.stderr
    here = json.loads(local.stdout)

    # progress goes to stderr: give the run a terminal there so that the bar is drawn as runs finish
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))  # a terminal 120 columns wide
    p = subprocess.Popen([sys.executable, "-m", "tricopter_gcs.cli", *common, "--out", str(tmp_path / "there"),
                          "--chunk", "25", "--scheduler", cluster["address"]],
                         stdout=subprocess.PIPE, stderr=slave, stdin=subprocess.DEVNULL, cwd=REPO)
    os.close(slave)
    err: list[bytes] = []
    reader = threading.Thread(target=_drain, args=(master, err), daemon=True)
    reader.start()
    victim = cluster["addresses"]["victim"]
    client = cluster["client"]
    try:
        # mid-run: a chunk of ours has been on the victim for 0.2 s (its first chunk also loads the compiled
        # kernel, and a 1-thread worker holds a second chunk queued: each is there for longer than that)
        seen = {}

        def busy():
            now = time.monotonic()
            mine = [k for k in client.processing().get(victim, ()) if str(k).startswith("tricopter-gcs-")]
            for k in mine:
                seen.setdefault(k, now)
            return any(now - seen[k] > 0.2 for k in mine)

        _wait(busy, 120, "the victim worker to be running a chunk")
        os.killpg(cluster["procs"]["victim"].pid, signal.SIGKILL)
        out, _ = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        reader.join(timeout=10)
        os.close(master)
    stderr = b"".join(err).decode(errors="replace")
    assert p.returncode == 0, stderr[-3000:]
    there = json.loads(out)
    ran = there.pop("ran_on")
    # nothing lost: every run is there and every statistic of every run is bit for bit the local one
    for d in (here, there):
        for k in ("wall_time_s", "runs_per_s", "output_file"):
            d.pop(k)
    assert there == here
    assert here["runs"] == 200 and here["settling_time_s"]["x"]["settled"] == 200
    # the output says what was retried and where the runs went
    assert ran["workers_lost"] == [victim]
    assert ran["tasks_retried"] >= 1 and ran["items_retried"] == 25 * ran["tasks_retried"]
    assert ran["tasks"] == 8 and sum(ran["workers"].values()) == 8
    assert ran["workers"].get(cluster["addresses"]["keeper"], 0) >= ran["tasks_retried"]
    # progress as runs finish: the bar went through intermediate counts (chunks of 25) up to 200
    counts = {int(n) for n in re.findall(r"(\d+)/200", stderr)}
    assert 200 in counts and len(counts - {0, 200}) >= 2, stderr[-2000:]
