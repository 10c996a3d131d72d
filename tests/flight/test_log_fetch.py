"""The hover test's log download after the landing (flight/log_fetch.py) on a link that drops out and on an
operator who skips it: the chunks received are kept in flight.ulg.part, the summary names the `logs download`
command, and that command (the real CLI, over loopback UDP to a scripted vehicle serving the same log)
fetches only the rest, byte for byte. Issue 25: a slow link's log download resumes after a drop and can be
skipped for later."""
from __future__ import annotations

import _thread
import json
import subprocess
import threading
import time

from harness.paths import CLI, env
from harness.udp_log_vehicle import log_vehicle
from harness.udp_ports import free_udp_port
from tricopter_gcs.flight.log_fetch import fetch_flight_log
from tricopter_gcs.link.log_download import LOG_DATA_CHUNK

SIZE = 40_000  # 445 chunks
N_CHUNKS = -(-SIZE // LOG_DATA_CHUNK)


def _log_root(tmp_path):
    d = tmp_path / "vehicle" / "log" / "2026-12-24"
    d.mkdir(parents=True)
    data = bytes((i * 7 + 3) % 253 for i in range(SIZE))
    (d / "10_00_00.ulg").write_bytes(data)
    return tmp_path / "vehicle" / "log", data


class _Vehicle:
    def __init__(self, root, chunks_per_s: float, quiet_after: int | None) -> None:
        self.port = free_udp_port()
        self.stop = threading.Event()
        self.th = threading.Thread(target=log_vehicle, args=(self.port, root, self.stop, chunks_per_s, quiet_after),
                                   daemon=True)
        self.th.start()
        self.url = f"udpin:127.0.0.1:{self.port}"

    def close(self) -> None:
        self.stop.set()
        self.th.join(timeout=5)


def _resume_with_the_cli(tmp_path, root, out, data) -> dict:
    """The command the summary names, against a vehicle that now serves every chunk."""
    v = _Vehicle(root, chunks_per_s=2000.0, quiet_after=None)
    try:
        p = subprocess.run(CLI + ["logs", "download", "--latest", "-o", str(out), "--url", v.url, "--json"],
                           capture_output=True, text=True, env=env(), timeout=120)
    finally:
        v.close()
    assert p.returncode == 0, p.stderr[-1500:]
    assert out.read_bytes() == data
    assert not out.with_name(out.name + ".part").exists()
    return json.loads(p.stdout)


def test_a_drop_mid_download_keeps_the_chunks_and_logs_download_fetches_only_the_rest(tmp_path):
    root, data = _log_root(tmp_path)
    out_dir = tmp_path / "results"
    out_dir.mkdir()
    said, seen, events = [], [], []
    v = _Vehicle(root, chunks_per_s=400.0, quiet_after=150)
    try:
        summary = fetch_flight_log(v.url, set(), out_dir, lambda kind, **d: events.append((kind, d)),
                                   say=said.append, progress=lambda n, size: seen.append((n, size)),
                                   stall_timeout_s=1.0)
    finally:
        v.close()
    assert summary["ok"] is False and summary["skipped"] is False
    assert "chunks still missing" in summary["detail"]
    assert "tricopter-gcs logs download 0 -o " in summary["detail"] and "fetches only the rest" in summary["detail"]
    assert summary["partial"] == "flight.ulg.part" and (out_dir / "flight.ulg.part").exists()
    assert not (out_dir / "flight.ulg").exists()  # nothing half-written under the log's own name
    assert len(said) == 1 and "40 kB" in said[0] and "Ctrl-C skips it" in said[0]
    assert seen and all(size == SIZE for _, size in seen) and [n for n, _ in seen] == sorted(n for n, _ in seen)
    kept = int(summary["detail"].split(";")[1].split()[0])
    assert 0 < kept < N_CHUNKS and seen[-1][0] == sum(min(LOG_DATA_CHUNK, SIZE - k * LOG_DATA_CHUNK)
                                                       for k in range(kept))
    assert events == [("log_download", summary)]
    res = _resume_with_the_cli(tmp_path, root, out_dir / "flight.ulg", data)
    assert res["chunks_received"] == N_CHUNKS - kept  # only the rest came over the link


def test_ctrl_c_during_the_download_skips_it_and_keeps_what_came(tmp_path):
    root, data = _log_root(tmp_path)
    out_dir = tmp_path / "results"
    out_dir.mkdir()
    v = _Vehicle(root, chunks_per_s=100.0, quiet_after=None)   # 4.5 s for the whole log

    def ctrl_c_after_some(n: int, size: int) -> None:
        if n >= 50 * LOG_DATA_CHUNK and not fired:
            fired.append(time.monotonic())
            _thread.interrupt_main()   # the KeyboardInterrupt a Ctrl-C raises in the main thread

    fired: list = []
    try:
        summary = fetch_flight_log(v.url, set(), out_dir, lambda kind, **d: None, progress=ctrl_c_after_some)
    finally:
        v.close()
    assert fired, "the download ended before the interrupt"
    assert summary["ok"] is False and summary["skipped"] is True
    assert summary["detail"].startswith("skipped (Ctrl-C); ") and "fetches only the rest" in summary["detail"]
    kept = int(summary["detail"].split(";")[1].split()[0])
    assert 50 <= kept < N_CHUNKS
    res = _resume_with_the_cli(tmp_path, root, out_dir / "flight.ulg", data)
    assert res["chunks_received"] == N_CHUNKS - kept


def test_a_whole_download_leaves_no_part_file(tmp_path):
    root, data = _log_root(tmp_path)
    out_dir = tmp_path / "results"
    out_dir.mkdir()
    v = _Vehicle(root, chunks_per_s=2000.0, quiet_after=None)
    try:
        summary = fetch_flight_log(v.url, set(), out_dir, lambda kind, **d: None)
    finally:
        v.close()
    assert summary["ok"] is True and summary["size_verified"] is True
    assert (out_dir / "flight.ulg").read_bytes() == data and not (out_dir / "flight.ulg.part").exists()
