"""Cost per frame of the link's receive path: every frame decoded (pymavlink, CRC, message object) against
frames of unwanted ids stepped over from their headers (``MavCodec.parse(data, only=...)``, what
``Link.recv(types=...)`` does), on datagrams packed as PX4 packs them (up to 1,500 bytes). Two mixes: PX4
SITL's telemetry alone (what a reader waiting for one reply throws away), and a log download (LOG_DATA with
telemetry between, 135 telemetry frames per 512 LOG_DATA as measured on PX4 v1.16.0 SITL at lockstep speed).

    python benchmarks/bench_link_recv.py

Prints microseconds per frame for each mix and path."""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tricopter_gcs.link.codec import MavCodec, message_id  # noqa: E402


def _telemetry(enc: MavCodec, k: int) -> bytes:
    kind = k % 4
    if kind == 0:
        return enc.encode("ATTITUDE", time_boot_ms=k, roll=0.1, pitch=0.2, yaw=0.3, rollspeed=0, pitchspeed=0, yawspeed=0)
    if kind == 1:
        return enc.encode("LOCAL_POSITION_NED", time_boot_ms=k, x=1, y=2, z=-0.45, vx=0, vy=0, vz=0)
    if kind == 2:
        return enc.encode("ATTITUDE_QUATERNION", time_boot_ms=k, q1=1, q2=0, q3=0, q4=0, rollspeed=0, pitchspeed=0,
                          yawspeed=0)
    return enc.encode("HIGHRES_IMU", time_usec=k, xacc=0, yacc=0, zacc=-9.8, xgyro=0, ygyro=0, zgyro=0, xmag=0,
                      ymag=0, zmag=0, abs_pressure=1013, diff_pressure=0, pressure_alt=0, temperature=20,
                      fields_updated=0)


def _datagrams(frames: list[bytes]) -> list[bytes]:
    out, cur = [], b""
    for f in frames:
        if len(cur) + len(f) > 1500:
            out.append(cur)
            cur = b""
        cur += f
    return out + ([cur] if cur else [])


def _per_frame_us(grams: list[bytes], n_frames: int, only) -> float:
    best = float("inf")
    for _ in range(5):
        dec = MavCodec()
        t0 = time.perf_counter()
        for g in grams:
            dec.parse(g, only)
        best = min(best, time.perf_counter() - t0)
    return best / n_frames * 1e6


def main() -> int:
    enc = MavCodec(source_system=1, source_component=1)
    telemetry = [_telemetry(enc, k) for k in range(20000)]
    download = []
    for k in range(20000):
        download.append(enc.encode("LOG_DATA", id=0, ofs=90 * k, count=90, data=[k % 256] * 90))
        if k % 512 < 135:
            download.append(_telemetry(enc, k))
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    for name, frames, only in (("telemetry, waiting for a PARAM_VALUE", telemetry, {"PARAM_VALUE"}),
                               ("log download", download, {"LOG_DATA"})):
        grams = _datagrams(frames)
        ids = frozenset({message_id(n) for n in only} | {message_id("HEARTBEAT")})
        full, stepped = _per_frame_us(grams, len(frames), None), _per_frame_us(grams, len(frames), ids)
        print(f"{name}: {len(frames)} frames in {len(grams)} datagrams; every frame decoded {full:.2f} us/frame, "
              f"unwanted ids stepped over {stepped:.2f} us/frame ({full / stepped:.1f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
