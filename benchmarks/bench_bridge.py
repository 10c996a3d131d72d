"""Benchmark of the SITL bridge: lockstep steps per second with a minimal client, and the bridge's own cost
per step (target <= 200 us, so that it could keep PX4 SITL above 20x real time at 250 Hz).

    /tmp/venv0/bin/python benchmarks/bench_bridge.py [--steps 5000]

The client runs in its own process (as PX4 does) so that it does not share the bridge's interpreter lock:
it frames the bridge's bytes by MAVLink 2 lengths, reads time_usec of each HIL_SENSOR and answers with one
HIL_ACTUATOR_CONTROLS (hover controls). The bridge's cost is measured inside the bridge, from the moment
the reply's bytes are received to the moment the next sensors are sent (parse, physics, sensors, encode,
send, log), and reported by ``Bridge.stats().cost_summary()``.
"""
from __future__ import annotations

import argparse
import math
import os
import select
import socket
import struct
import subprocess
import sys
import tempfile
import time

HIL_SENSOR_ID = 107


def client(port: int, steps: int) -> None:
    from tricopter_gcs.link.codec import MavCodec

    codec = MavCodec(1, 1)
    s = socket.create_connection(("127.0.0.1", port), timeout=5)
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    ctl = [0.567, 0.567, 0.574, -0.345] + [0.0] * 12
    s.sendall(codec.encode("HEARTBEAT", type=0, autopilot=12, base_mode=0, custom_mode=0, system_status=0,
                           mavlink_version=3))
    buf = b""
    n_sensor = 0
    replies = 0
    t0 = None
    while replies < steps:
        r, _, _ = select.select([s], [], [], 5.0)
        if not r:
            raise SystemExit("client: no data for 5 s")
        data = s.recv(65536)
        if not data:
            break
        buf += data
        i = 0
        while True:
            j = buf.find(b"\xfd", i)
            if j < 0 or len(buf) - j < 12:
                buf = buf[j:] if j >= 0 else b""
                break
            plen = buf[j + 1]
            flen = 10 + plen + 2 + (13 if buf[j + 2] & 1 else 0)
            if len(buf) - j < flen:
                buf = buf[j:]
                break
            msgid = buf[j + 7] | (buf[j + 8] << 8) | (buf[j + 9] << 16)
            if msgid == HIL_SENSOR_ID:
                n_sensor += 1
                t_us = struct.unpack_from("<Q", buf, j + 10)[0]
                if n_sensor > 14:
                    if t0 is None:
                        t0 = (time.perf_counter(), t_us)
                    s.sendall(codec.encode("HIL_ACTUATOR_CONTROLS", time_usec=t_us, controls=ctl, mode=129, flags=1))
                    replies += 1
            i = j + flen
    t1 = time.perf_counter()
    sim_s = (t_us - t0[1]) * 1e-6
    wall = t1 - t0[0]
    print(f"CLIENT {replies} {wall:.6f} {sim_s:.6f}", flush=True)
    s.close()


def micro() -> None:
    import numpy as np

    from sitl_bridge import hil_codec
    from sitl_bridge.plant import Plant
    from sitl_bridge.sensors import SensorSuite
    from tricopter_gcs.io import load_vehicle
    from tricopter_gcs.link.codec import MavCodec

    v = load_vehicle()
    p = Plant(v)
    s = SensorSuite(seed=0)
    c = MavCodec(1, 51)
    d = MavCodec(255, 190)
    frame = c.encode("HIL_ACTUATOR_CONTROLS", time_usec=1, controls=[0.5] * 16, mode=129, flags=1)
    n = 5000

    def timeit_n(fn, k):
        fn()
        t = time.perf_counter()
        for _ in range(k):
            fn()
        return (time.perf_counter() - t) / k * 1e6

    def timeit(fn):
        return timeit_n(fn, n)

    t_us = [4000]

    def sample():
        t_us[0] += 4000
        return s.sample(t_us[0], p.x, p.rotation_frd_to_ned, p.sf, p.landed)

    fr = sample()
    print("component costs (us per call, this machine):")
    # the plant in the air (2 sub-steps), standing on its feet (contact sub-steps), and a touchdown
    air = Plant(v)

    def step_air():
        if air.t_s > 10.0 or air.x[2] > -50.0:
            air.reset(pos_ned_m=(0.0, 0.0, -500.0))
        air.step(0.004)

    n_ground = int(math.ceil(0.004 / p.contact_substep_s - 1e-9))
    drop = Plant(v)

    def touchdown():  # one 0.2 s drop at 1.5 m/s onto the feet (50 steps), per step
        drop.reset(pos_ned_m=(0.0, 0.0, -0.01), vel_ned_m_s=(0.0, 0.0, 1.5), euler_rad=(0.1, -0.05, 0.0))
        for _ in range(50):
            drop.step(0.004)

    t_air = timeit(step_air)
    t_ground = timeit(lambda: p.step(0.004))
    t_drop = timeit_n(touchdown, 200) / 50
    print(f"  plant.step(4 ms) in the air, 2 sub-steps       {t_air:7.1f}")
    print(f"  plant.step(4 ms) on its feet, {n_ground} contact sub-steps {t_ground:7.1f}")
    print(f"  plant.step(4 ms) through a touchdown           {t_drop:7.1f}")
    print(f"  => ground contact costs {t_ground - t_air:+.1f} us per step while on or near the floor")
    print(f"  plant.set_controls                 {timeit(lambda: p.set_controls([0.5] * 16)):7.1f}")
    print(f"  sensors.sample                     {timeit(sample):7.1f}")
    print(f"  encode HIL_SENSOR                  {timeit(lambda: c.encode('HIL_SENSOR', **hil_codec.hil_sensor_fields(fr))):7.1f}")
    x = p.x
    sf = np.zeros(3)
    print(f"  encode HIL_STATE_QUATERNION        {timeit(lambda: c.encode('HIL_STATE_QUATERNION', **hil_codec.hil_state_quaternion_fields(1, x, sf, (53.0, -2.0, 50.0)))):7.1f}")
    print(f"  parse HIL_ACTUATOR_CONTROLS        {timeit(lambda: d.parse(frame)):7.1f}")


def lockstep(steps: int, with_log: bool) -> dict:
    from sitl_bridge.bridge import Bridge, BridgeConfig
    from tricopter_gcs.io import load_vehicle

    tmp = tempfile.mkdtemp(prefix="bench_bridge_")
    cfg = BridgeConfig(port=0, log_path=os.path.join(tmp, "gt.csv") if with_log else None)
    bridge = Bridge(load_vehicle(), cfg)
    h = bridge.run_in_thread()
    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, __file__, "--client", str(h.port), "--steps", str(steps)],
                            stdout=subprocess.PIPE, text=True, env=env)
    out, _ = proc.communicate(timeout=600)
    st = h.stop()
    line = [ln for ln in out.splitlines() if ln.startswith("CLIENT")][0].split()
    replies, wall, sim = int(line[1]), float(line[2]), float(line[3])
    cost = st.cost_summary()
    return {"steps": replies, "wall_s": wall, "sim_s": sim, "steps_per_s": replies / wall, "rtf": sim / wall, **cost}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--client", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--steps", type=int, default=5000)
    a = ap.parse_args()
    if a.client is not None:
        client(a.client, a.steps)
        return
    print(f"bench_bridge: {os.cpu_count()} CPUs, python {sys.version.split()[0]}")
    micro()
    for with_log in (False, True):
        r = lockstep(a.steps, with_log)
        print(f"lockstep {'with' if with_log else 'without'} ground-truth log: {r['steps']} steps in {r['wall_s']:.2f} s "
              f"= {r['steps_per_s']:.0f} steps/s ({r['rtf']:.1f}x real time at 250 Hz); bridge cost per step: "
              f"mean {r['mean_us']:.0f} us, p50 {r['p50_us']:.0f} us, p99 {r['p99_us']:.0f} us, max {r['max_us']:.0f} us "
              f"(target <= 200 us); in CPU time of the bridge thread: mean {r['cpu_mean_us']:.0f} us, "
              f"p50 {r['cpu_p50_us']:.0f} us, p99 {r['cpu_p99_us']:.0f} us")


if __name__ == "__main__":
    main()
