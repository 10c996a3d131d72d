"""Benchmark: PX4 parameter push/verify and pull over loopback UDP against the PX4-semantics vehicle.

    python benchmarks/bench_params.py [--repeat 3] [--no-mavproxy]

Figures (targets from issue 5):
* push + verify 100 parameters, clean link            (< 1 s)
* push + verify 100 parameters, 30 % loss both ways   (< 5 s)  (plus 5 % duplicated, 5 % reordered)
* pull 1,000 parameters, clean link                   (< 2 s)
* the same pull by MAVProxy (``param fetch``) on the same vehicle, if MAVProxy installs from PyPI into a
  throwaway venv under /tmp (it is never a dependency of the project).

The vehicle streams a list at ``--list-rate-hz`` (default 2000/s; PX4 v1.16.0 SITL was measured at about
230/s, 888 parameters in 3.9 s, which bounds any client on real PX4).
"""
from __future__ import annotations

import argparse
import os
import select
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sitl_bridge.vehicle.param_defaults import default_px4_params  # noqa: E402
from sitl_bridge.vehicle.param_server import PX4ParamServer  # noqa: E402
from sitl_bridge.param_vehicle import LossyUdpProxy, ParamResponder  # noqa: E402
from tricopter_gcs.link.connection import open_link  # noqa: E402
from tricopter_gcs.link.param_pull import pull  # noqa: E402
from tricopter_gcs.link.param_push import push  # noqa: E402
from tricopter_gcs.px4.params import ParamSet, ParamType  # noqa: E402

MAVPROXY_VENV = Path(os.environ.get("MAVPROXY_VENV", "/tmp/mavproxy-venv"))


def thousand() -> ParamSet:
    ps = default_px4_params()
    used = PX4ParamServer(ps).used_names()[:1000]
    out = ParamSet(ps[n] for n in used)
    assert PX4ParamServer(out).param_count == 1000
    return out


def hundred(base: ParamSet, offset: float) -> ParamSet:
    f = [p for p in base.values() if p.type is ParamType.REAL32 and not p.name.startswith("CA_")][:80]
    i = [p for p in base.values() if p.type is ParamType.INT32 and not p.name.startswith(("CA_", "SYS_", "MAV_"))][:20]
    return ParamSet([p.with_value(p.value + offset) for p in f] + [p.with_value(p.value + int(offset) + 1) for p in i])


def bench_push(loss: float, repeat: int, rate: float) -> list[float]:
    base = default_px4_params()
    times = []
    with ParamResponder(params=base, heartbeat_period_s=0.1, list_rate_hz=rate) as r:
        for k in range(repeat):
            desired = hundred(base, 1.0 + k)
            if loss > 0:
                proxy = LossyUdpProxy(r.port, drop=loss, duplicate=0.05, reorder=0.05, seed=100 + k).start()
                url = proxy.url
            else:
                proxy, url = None, r.url
            try:
                with open_link(url, heartbeat_timeout_s=5) as link:
                    t0 = time.perf_counter()
                    rep = push(link, desired)
                    dt = time.perf_counter() - t0
                assert rep.status == "done" and len(rep.verified) == 100, rep.status
                for n, p in desired.items():
                    assert r.server.param(n).same_value(p)
                times.append(dt)
            finally:
                if proxy is not None:
                    proxy.close()
    return times


def bench_pull(repeat: int, rate: float, loss: float = 0.0) -> list[float]:
    ps = thousand()
    times = []
    with ParamResponder(params=ps, heartbeat_period_s=0.1, list_rate_hz=rate) as r:
        for k in range(repeat):
            proxy = LossyUdpProxy(r.port, drop=loss, seed=200 + k).start() if loss > 0 else None
            url = proxy.url if proxy is not None else r.url
            with open_link(url, heartbeat_timeout_s=5) as link:
                t0 = time.perf_counter()
                rep = pull(link)
                dt = time.perf_counter() - t0
            if proxy is not None:
                proxy.close()
            assert rep.params == r.server.params() and len(rep.params) == 1000
            times.append(dt)
    return times


def mavproxy_exe() -> tuple[Path | None, str]:
    exe = MAVPROXY_VENV / "bin" / "mavproxy.py"
    if exe.exists():
        return exe, "already installed"
    try:
        subprocess.run([sys.executable, "-m", "venv", str(MAVPROXY_VENV)], check=True, capture_output=True,
                       timeout=300)
        res = subprocess.run([str(MAVPROXY_VENV / "bin" / "pip"), "install", "-q", "MAVProxy"],
                             capture_output=True, text=True, timeout=900)
    except (subprocess.SubprocessError, OSError) as exc:
        return None, f"venv/pip failed: {exc}"
    if res.returncode != 0 or not exe.exists():
        tail = (res.stderr or res.stdout).strip().splitlines()[-1:] or ["?"]
        return None, f"pip install MAVProxy failed: {tail[0]}"
    return exe, "installed into " + str(MAVPROXY_VENV)


def bench_mavproxy(exe: Path, repeat: int, rate: float) -> tuple[list[float], list[int], str]:
    ps = thousand()
    times, counts = [], []
    out = subprocess.run([str(exe), "--version"], capture_output=True, text=True, timeout=60).stdout
    version = next((ln.split(":", 1)[1].strip() for ln in out.splitlines() if "Version" in ln), "?")
    for _ in range(repeat):
        with ParamResponder(params=ps, heartbeat_period_s=0.1, list_rate_hz=rate) as r:
            cmd = [str(exe), f"--master=udpout:127.0.0.1:{r.port}", "--mav20", "--non-interactive", "--no-state",
                   "--default-modules=param", "--cmd=param fetch"]
            env = dict(os.environ, PYTHONUNBUFFERED="1")
            p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
            t_detect = t_done = None
            n = 0
            deadline = time.monotonic() + 60
            try:
                while time.monotonic() < deadline:
                    ready, _, _ = select.select([p.stdout], [], [], 0.5)
                    if not ready:
                        continue
                    line = p.stdout.readline()
                    if not line:
                        break
                    if "Detected vehicle" in line and t_detect is None:
                        t_detect = time.perf_counter()
                    if line.startswith("Received") and "parameters" in line:
                        t_done = time.perf_counter()
                        n = int(line.split()[1])
                        break
            finally:
                p.kill()
                p.wait()
            if t_detect is not None and t_done is not None:
                times.append(t_done - t_detect)
                counts.append(n)
    return times, counts, version


def fmt(ts: list[float]) -> str:
    return f"median {statistics.median(ts):.3f} s  (min {min(ts):.3f}, max {max(ts):.3f}, n={len(ts)})"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--list-rate-hz", type=float, default=2000.0)
    ap.add_argument("--no-mavproxy", action="store_true")
    a = ap.parse_args(argv)
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} cores, loopback UDP, vehicle list rate "
          f"{a.list_rate_hz:g}/s")
    t = bench_push(0.0, a.repeat, a.list_rate_hz)
    print(f"push+verify 100 params, clean link : {fmt(t)}   target < 1 s   {'OK' if max(t) < 1 else 'MISSED'}")
    t = bench_push(0.3, a.repeat, a.list_rate_hz)
    print(f"push+verify 100 params, 30 % loss  : {fmt(t)}   target < 5 s   {'OK' if max(t) < 5 else 'MISSED'}")
    t = bench_pull(a.repeat, a.list_rate_hz)
    print(f"pull 1000 params, clean link        : {fmt(t)}   target < 2 s   {'OK' if max(t) < 2 else 'MISSED'}")
    t = bench_pull(1, a.list_rate_hz, loss=0.3)
    print(f"pull 1000 params, 30 % loss         : {fmt(t)}   (no target; re-requests by index)")
    t = bench_pull(1, 230.0)
    print(f"pull 1000 params, vehicle at 230/s  : {fmt(t)}   (PX4 v1.16.0 SITL's measured list rate)")
    if a.no_mavproxy:
        print("MAVProxy: skipped (--no-mavproxy)")
        return 0
    exe, how = mavproxy_exe()
    if exe is None:
        print(f"MAVProxy: not compared ({how})")
        return 0
    mt, counts, version = bench_mavproxy(exe, a.repeat, a.list_rate_hz)
    if not mt:
        print(f"MAVProxy {version}: no 'Received N parameters' line within 60 s")
    else:
        print(f"MAVProxy {version} 'param fetch', same 1000, same vehicle (heartbeat seen -> 'Received "
              f"{counts[-1]} parameters'): {fmt(mt)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
