"""`download_log` on a slow link and on a vehicle that goes quiet: real MAVLink bytes on loopback UDP from a
scripted vehicle serving a file through the reference vehicle's log server, throttled.

The download gives up when no new chunk comes for `stall_timeout_s`, not after a fixed total time: under
load in CI an 18.9 MB PX4 SITL log came at 56 kB/s and the earlier 120 s total limit failed it half-way
(119,697 of 209,691 chunks missing) although every second brought new chunks."""
from __future__ import annotations

import threading
import time

import pytest

from tricopter_gcs.errors import LinkError
from tricopter_gcs.link.connection import open_link
from tricopter_gcs.link.log_download import LOG_DATA_CHUNK, download_log, list_logs
from harness.udp_log_vehicle import log_vehicle as _vehicle
from harness.udp_ports import free_udp_port

SIZE = 40_000  # 445 chunks


def _download(tmp_path, chunks_per_s: float, quiet_after: int | None = None, **kw):
    d = tmp_path / "log" / "2026-12-18"
    d.mkdir(parents=True)
    data = bytes((i * 13 + 5) % 251 for i in range(SIZE))
    (d / "10_00_00.ulg").write_bytes(data)
    port = free_udp_port()
    stop = threading.Event()
    th = threading.Thread(target=_vehicle, args=(port, tmp_path / "log", stop, chunks_per_s, quiet_after), daemon=True)
    th.start()
    try:
        with open_link(f"udpin:127.0.0.1:{port}", heartbeat_timeout_s=5.0) as link:
            (entry,) = list_logs(link)
            assert entry.size_bytes == SIZE
            t0 = time.monotonic()
            try:
                res = download_log(link, entry, tmp_path / "out.ulg", **kw)
            finally:
                took = time.monotonic() - t0
            return data, res, took
    finally:
        stop.set()
        th.join(timeout=5)


def test_a_slow_but_steady_link_finishes_past_the_stall_timeout(tmp_path):
    # 445 chunks at ~150 per second: about 3 s, three times the stall timeout, with chunks all the way
    data, res, took = _download(tmp_path, chunks_per_s=150.0, stall_timeout_s=1.0)
    assert took > 2.0  # longer than the stall timeout: only steady progress kept it going
    assert (tmp_path / "out.ulg").read_bytes() == data
    assert res.size_bytes == SIZE and res.chunks_received == -(-SIZE // LOG_DATA_CHUNK)


def test_a_vehicle_that_goes_quiet_fails_after_the_stall_timeout(tmp_path):
    with pytest.raises(LinkError, match=r"chunks still missing and no new chunk for 1 s"):
        _download(tmp_path, chunks_per_s=500.0, quiet_after=100, stall_timeout_s=1.0)
    assert not (tmp_path / "out.ulg").exists()  # nothing half-written


def test_a_total_limit_still_holds_when_given(tmp_path):
    with pytest.raises(LinkError, match=r"chunks still missing after 1 s"):
        _download(tmp_path, chunks_per_s=150.0, timeout_s=1.0, stall_timeout_s=10.0)
