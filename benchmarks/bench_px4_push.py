"""Parameter push against the real PX4 v1.16.0 SITL (issue 9 targets: the generated file onto a freshly
booted PX4 in under 1.5 s; a push with nothing to change in under 1 s).

    python benchmarks/bench_px4_push.py [--px4-dir DIR] [--boots 3] [--instance N]

Each boot: a fresh working folder, the bridge (lockstep, as fast as possible) and PX4 airframe 10016; then
``params push`` of the generated tuned configuration (the library call the CLI makes), then the same push
again. Prints each figure and the median.
"""
from __future__ import annotations

import argparse
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))  # harness.instances: free loop instances
from harness.instances import take_instance  # noqa: E402

from sitl_bridge.px4_process import Px4Process, find_px4_build, gcs_claim_url  # noqa: E402
from tricopter_gcs.link.connection import open_link  # noqa: E402
from tricopter_gcs.link.param_push import push  # noqa: E402
from tricopter_gcs.px4.metadata import param_table  # noqa: E402
from tricopter_gcs.px4.param_file import parse_param_text  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--px4-dir", default=None)
    ap.add_argument("--boots", type=int, default=3)
    ap.add_argument("--instance", type=int, default=None,
                    help="loop instance N (default: a free one, its ports locked and checked as the tests take them)")
    a = ap.parse_args()
    if a.instance is None:
        a.instance = take_instance()
    build = find_px4_build(a.px4_dir)
    cfg = REPO / "px4_params" / "abara-single-tilt-tricopter-tuned.params"
    desired, _ = parse_param_text(cfg.read_text(), str(cfg))
    table = param_table("1.16")
    reboot = lambda n: bool(n in table and table[n].reboot_required)  # noqa: E731
    full, noop = [], []
    for k in range(a.boots):
        with tempfile.TemporaryDirectory() as tmp:
            bridge = subprocess.Popen([sys.executable, "-m", "tricopter_gcs.cli", "sitl", "bridge", "--instance",
                                       str(a.instance), "--speed", "max", "--no-log", "--sessions", "1",
                                       "--px4-params", str(cfg)], stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL)
            px4 = Px4Process(build, Path(tmp) / "rootfs", a.instance)
            px4.start()
            try:
                with open_link(gcs_claim_url(a.instance), heartbeat_timeout_s=120) as link:
                    link.recv(types={"PARAM_VALUE"}, timeout_s=2.0)  # let PX4 finish its boot
                    t0 = time.perf_counter()
                    rep = push(link, desired, reboot_required=reboot)
                    full.append(time.perf_counter() - t0)
                    assert rep.status == "done", rep.status
                    t0 = time.perf_counter()
                    rep2 = push(link, desired, reboot_required=reboot)
                    noop.append(time.perf_counter() - t0)
                    assert rep2.status == "nothing_to_do", rep2.status
                    print(f"boot {k + 1}: generated file {full[-1]:.3f} s ({rep.n_sets_sent} sets, "
                          f"{len(rep.verified)} verified, {len(rep.unknown)} not on the vehicle); "
                          f"nothing to change {noop[-1]:.3f} s", flush=True)
            finally:
                px4.stop()
                bridge.wait(timeout=30)
    print(f"machine: {platform.machine()}, {platform.processor() or '?'}, Python {platform.python_version()}")
    print(f"push of the generated file: median {statistics.median(full):.3f} s (target < 1.5 s)")
    print(f"push with nothing to change: median {statistics.median(noop):.3f} s (target < 1 s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
