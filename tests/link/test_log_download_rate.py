"""`download_log` paces itself to a serial line that drops what overflows its buffer: a vehicle that sends
LOG_DATA blindly, as PX4 SITL does (harness.serial_log_vehicle), behind the test's rate-limited pty line
(harness.serial_link: ``baud / 10`` bytes/s, a transmit buffer of a flight controller's size that drops the
frames beyond), the ground side through the router as ``logs download`` and the hover test open a serial port.

Asking for the whole file in one request, the vehicle wrote every chunk at once, the line kept the first
buffer's worth and dropped the rest (80 % of the chunks the vehicle sent at 57600), and the download ran at
52 % of the line's bytes at 57600 and 23 % at 921600. In windows that follow the line it runs at about 76 and
71 % (LOG_DATA's payload is 90 of its 109 bytes on the wire: 83 % at most) and the line drops a few per cent
of the frames, so the vehicle's own telemetry gets through beside it."""
from __future__ import annotations

import random

import pytest

from harness.serial_link import ThrottledLine
from harness.serial_log_vehicle import serial_log_vehicle
from tricopter_gcs.link.log_download import download_log, list_logs
from tricopter_gcs.link.router import open_routed_link


def _download(tmp_path, baud: int, size: int, min_share: float, stream_B_s: float = 0.0):
    """Download a ``size``-byte log over a ``baud`` line; fails (LinkError) when it has not come whole by the
    time ``min_share`` of the line's bytes would have carried it. (result, line, vehicle, the log's bytes)."""
    d = tmp_path / "log" / "2026-12-18"
    d.mkdir(parents=True)
    data = random.Random(baud).randbytes(size)
    (d / "10_00_00.ulg").write_bytes(data)
    with ThrottledLine(baud) as line, serial_log_vehicle(line.px4_dev, tmp_path / "log", stream_B_s) as veh:
        with open_routed_link(f"serial:{line.gcs_dev}:{baud}", heartbeat_timeout_s=5.0) as link:
            (entry,) = list_logs(link)
            res = download_log(link, entry, tmp_path / "out.ulg", timeout_s=size / (min_share * line.rate_B_s))
    assert (tmp_path / "out.ulg").read_bytes() == data
    print(f"{baud} baud, {stream_B_s:g} B/s of streams: {res.rate_bytes_s:.0f} B/s = "
          f"{res.rate_bytes_s / line.rate_B_s:.0%} of {line.rate_B_s:.0f}; {res.requests} requests, "
          f"{veh.sent_chunks} chunks and {veh.sent_frames} frames in all sent, line dropped {line.frames_dropped['px4_to_gcs']} frames")
    return res, line, veh


@pytest.mark.parametrize("baud, size, min_share", [(57600, 36_000, 0.65), (921600, 400_000, 0.5)])
def test_a_blind_vehicle_behind_a_lossy_line_downloads_near_the_line_rate(tmp_path, baud, size, min_share):
    res, line, veh = _download(tmp_path, baud, size, min_share)
    assert res.rate_bytes_s >= min_share * line.rate_B_s
    # paced: the line dropped few of the chunks the vehicle sent (80 % when asked for the whole file at once)
    assert line.frames_dropped["px4_to_gcs"] <= 0.1 * veh.sent_chunks


def test_the_download_leaves_room_for_the_vehicles_streams(tmp_path):
    # PX4's Config-mode streams at 57600 (2880 B/s, half the line) beside the download: the log takes most
    # of the rest and the line drops few frames (asked for at once, this log lost 701 of 1491, telemetry too)
    res, line, veh = _download(tmp_path, 57600, 18_000, 0.3, stream_B_s=2880.0)
    assert res.rate_bytes_s >= 0.3 * line.rate_B_s
    assert line.frames_dropped["px4_to_gcs"] <= 0.1 * veh.sent_frames
