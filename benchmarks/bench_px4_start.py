"""Real-PX4 start-ups: does every `sitl up --autopilot px4` come up configured? (issue 27: ready means configured)

    python benchmarks/bench_px4_start.py [--starts 20] [--hogs 2] [--px4-dir DIR] [--record FILE.jsonl]

Each start: a fresh working folder and the library call behind ``tricopter-gcs sitl up --autopilot px4
--speed max`` (configure boot, store, restart, verify push, EKF origin, pre-arm checks). Then, to read the
parameters PX4 booted with from its own log, it arms on the ground over the GCS link, disarms 1 s later and
reads the flight log's initial parameters. Per start it prints: boots, whether the verify push had to set
anything, whether the log's initial parameters equal the generated configuration (every parameter of the
file PX4 has), the wall time to ready. ``--hogs K`` runs K CPU-bound processes beside the whole series.
Exit 1 when any start failed, came up unconfigured or logged other initial values.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import struct
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

from harness.instances import take_instance  # noqa: E402
from sitl_bridge.px4_process import find_px4_build, gcs_claim_url  # noqa: E402
from sitl_bridge.px4_loop import Px4Loop, Px4LoopConfig  # noqa: E402
from tricopter_gcs.errors import InputError, LinkError  # noqa: E402
from tricopter_gcs.px4.param_file import parse_param_text  # noqa: E402


def _hog() -> None:  # pragma: no cover - a CPU-bound job
    while True:
        pass


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", float(x)))[0]


def logged_differences(log: Path, desired) -> list[str]:
    """Parameters of the configuration whose value in the log's initial parameters differs (absent: skipped,
    as the push skips names the target lacks)."""
    from tricopter_gcs.analysis.ulog_loader import load_ulog

    init = load_ulog(log, topics=["vehicle_status"]).initial_parameters
    bad = []
    for n in desired:
        if n not in init:
            continue
        want, got = desired[n].value, init[n]
        if (_f32(got) != _f32(want)) if isinstance(want, float) else int(got) != int(want):
            bad.append(f"{n} {got} (file {want})")
    return bad


def arm_briefly(loop: Px4Loop) -> Path | None:
    from tricopter_gcs.link.commands import arm, disarm
    from tricopter_gcs.link.connection import open_link

    before = set(loop._logs())
    with open_link(loop.report["gcs_url"], heartbeat_timeout_s=30) as link:
        if not arm(link, timeout_s=6.0).accepted:
            return None
        time.sleep(1.0)
        disarm(link, force=True, timeout_s=6.0)
        end = time.monotonic() + 20
        while time.monotonic() < end:
            link.recv(timeout_s=0.2)  # keep the GCS heartbeat going while PX4 closes the log
            new = [p for p in loop._logs() if p not in before]
            if new and time.monotonic() > end - 17:
                sizes = [p.stat().st_size for p in new]
                time.sleep(0.5)
                if [p.stat().st_size for p in new] == sizes:
                    return new[-1]
    return None


def one_start(build, k: int, work: Path) -> dict:
    n = take_instance()
    cfg = Px4LoopConfig(build=build, rootfs=work / f"start{k}", instance=n, speed="max")
    loop = Px4Loop(cfg)
    row: dict = {"start": k, "instance": n}
    t0 = time.monotonic()
    try:
        rep = loop.start()
        row.update(ready=True, ready_wall_s=round(time.monotonic() - t0, 2), boots=rep["boots"],
                   verify_push=rep["verify_push"]["status"], verify_sets=rep["verify_push"]["sets"],
                   relost=rep.get("reboots_for_lost_configuration"), warnings=rep.get("warnings", []))
        desired, _ = parse_param_text(Path(rep["rootfs"], "tricopter-gcs-applied.params").read_text(), "applied")
        log = arm_briefly(loop)
        row["log"] = None if log is None else str(log)
        row["log_differences"] = None if log is None else logged_differences(log, desired)
    except (InputError, LinkError, OSError) as exc:
        row.update(ready=False, error=str(exc)[:300], wall_s=round(time.monotonic() - t0, 2))
    finally:
        loop.stop()
    row["configured"] = bool(row.get("ready") and row.get("verify_push") == "nothing_to_do"
                             and row.get("log_differences") == [])
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=20)
    ap.add_argument("--hogs", type=int, default=0, help="CPU-bound processes beside the series")
    ap.add_argument("--px4-dir", default=None)
    ap.add_argument("--record", default=None, help="append one JSON line for the series")
    a = ap.parse_args()
    build = find_px4_build(a.px4_dir)
    hogs = [multiprocessing.Process(target=_hog, daemon=True) for _ in range(a.hogs)]
    for h in hogs:
        h.start()
    rows = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for k in range(a.starts):
                r = one_start(build, k, Path(tmp))
                r["load_average_1min"] = round(os.getloadavg()[0], 2)
                rows.append(r)
                print(json.dumps({key: r.get(key) for key in ("start", "ready", "ready_wall_s", "boots",
                                                                 "verify_push", "verify_sets", "log_differences",
                                                                 "configured", "error")}), flush=True)
    finally:
        for h in hogs:
            h.terminate()
    ok = sum(r["configured"] for r in rows)
    walls = sorted(r["ready_wall_s"] for r in rows if r.get("ready"))
    summary = {"starts": len(rows), "configured": ok, "ready": sum(bool(r.get("ready")) for r in rows),
               "extra_boots": sum(max(0, (r.get("boots") or 2) - 2) for r in rows), "hogs": a.hogs,
               "ready_wall_s_min": walls[0] if walls else None, "ready_wall_s_max": walls[-1] if walls else None,
               "ready_wall_s_median": walls[len(walls) // 2] if walls else None,
               "load_average_1min_max": max((r["load_average_1min"] for r in rows), default=None),
               "machine": f"{platform.machine()}, {os.cpu_count()} cores", "date": time.strftime("%Y-%m-%d")}
    print(f"bench_px4_start: {ok} of {len(rows)} starts ready and configured (verify push nothing to do, the log's "
          f"initial parameters the generated ones); {summary['extra_boots']} extra boot(s); ready in "
          f"{summary['ready_wall_s_min']}-{summary['ready_wall_s_max']} s (median {summary['ready_wall_s_median']}); "
          f"{a.hogs} CPU-bound job(s) beside")
    if a.record:
        with open(a.record, "a") as fh:
            fh.write(json.dumps({"summary": summary, "rows": rows}) + "\n")
    return 0 if ok == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
