"""The push fault matrix (issue 27): `tricopter-gcs params push` of the generated file, a real subprocess,
through the loopback relay (sitl_bridge/vehicle/relay.py) to the parameter vehicle.

Links: delay {0, 50, 300} ms x rate cap towards the vehicle {none, 30 packets/s} x loss {0, 10, 30} % (each
direction). Interruptions: SIGINT, SIGTERM, a 10 s link cut, each before the first set ("plan"), mid-apply and
mid-verify. Every cell's verdict: the vehicle's raw values are exactly its old or new state, and what exit
code and last line say agrees (a cell "FAILS" otherwise). Prints one row per cell and a summary.

    PYTHONPATH=$PWD python benchmarks/bench_push_matrix.py                  # every link clean, interruptions
                                                                            # on the links of --int-links
    PYTHONPATH=$PWD python benchmarks/bench_push_matrix.py --links 0/none/0,300/30/30 --events SIGINT
"""
from __future__ import annotations

import argparse
import itertools
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from harness.push_cells import Cell, run_cell  # noqa: E402

ALL_LINKS = [f"{d}/{r}/{lo}" for d, r, lo in itertools.product((0, 50, 300), ("none", 30), (0, 10, 30))]


def _link(spec: str) -> dict:
    d, r, lo = spec.split("/")
    return {"delay_ms": float(d), "rate": None if r == "none" else float(r), "loss": float(lo) / 100}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--links", default=",".join(ALL_LINKS), help="delay_ms/rate|none/loss_percent, comma separated")
    ap.add_argument("--int-links", default="0/none/0,50/30/10",
                    help="links on which every interruption x moment is tried")
    ap.add_argument("--events", default="SIGINT,SIGTERM,cut")
    ap.add_argument("--moments", default="plan,apply,verify")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    cells = [Cell(**_link(s)) for s in a.links.split(",") if s]
    for s in a.int_links.split(","):
        if s:
            for ev, mo in itertools.product(a.events.split(","), a.moments.split(",")):
                cells.append(Cell(**_link(s), event=ev, moment=mo))
    print(f"# {len(cells)} cells; host {os.uname().nodename}, {os.cpu_count()} CPUs, load average at start "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
    print(f"{'delay_ms':>8} {'rate':>5} {'loss':>5} {'event':>8} {'moment':>7} {'exit':>5} {'state':>6} {'says':>7} "
          f"{'s':>6}  verdict  last line", flush=True)
    bad = 0
    t0 = time.monotonic()
    for c in cells:
        with tempfile.TemporaryDirectory() as d:
            o = run_cell(c, Path(d), seed=a.seed)
        ok = o.state in ("old", "new") and o.says == o.state
        if c.event is None:
            ok = ok and o.state == "new" if c.loss == 0 else ok
        bad += not ok
        print(f"{c.delay_ms:8.0f} {c.rate or '-':>5} {c.loss * 100:4.0f}% {c.event or '-':>8} {c.moment or '-':>7} "
              f"{o.returncode:5d} {o.state:>6} {o.says:>7} {o.seconds:6.1f}  {'ok' if ok else 'FAIL':7}  "
              f"{o.last_line[:110]}", flush=True)
    print(f"# {len(cells)} cells, {bad} failed, {time.monotonic() - t0:.0f} s; load average at end "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
