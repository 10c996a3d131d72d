"""One serial port to real PX4 v1.16.0 SITL, as a Pixhawk's telemetry radio (57600 baud) or USB port
(921600): an extra PX4 MAVLink instance on a pseudo-terminal (``px4-mavlink start -d /dev/pts/X -b BAUD -m
config``, as issue 25 describes), the bytes across it limited to the baud rate (harness.serial_link), and every
ground tool on the far end through the router: parameters pulled and pushed (verified), the paper plan
through its gates and its flight, the log, with a --forward listener that must see the vehicle's heartbeats.

The figures (pull, push, gate and log times and rates) are printed as ``FIGURE`` lines (pytest -s) for
docs/serial-link.md. Skipped with the reason where ../shared/px4-sitl is absent."""
from __future__ import annotations

import json
import socket
import subprocess
import threading
import time

import pytest

from harness.hover_harness import PARAMS, Px4Loop, px4_skip_reason
from harness.instances import release_instance, take_instance
from harness.paths import CLI, PX4_DIR, env
from harness.px4_harness import PX4_TIMEOUT
from harness.serial_link import ThrottledLine, start_px4_serial
from tricopter_gcs.link.codec import MavCodec

_reason = px4_skip_reason()
pytestmark = [PX4_TIMEOUT, pytest.mark.px4, pytest.mark.skipif(_reason is not None, reason=_reason or "")]

BAUDS = (57600, 921600)
#: each baud rate's boot is its own xdist group (tests/conftest.py): the two boots run in parallel lanes
XDIST_GROUP_BY = "px4_serial"
#: topic, interval in ms: what a hover test's review needs, at rates a radio can download afterwards
LOGGER_TOPICS = """vehicle_status 500
vehicle_land_detected 500
vehicle_local_position 100
vehicle_attitude 100
vehicle_local_position_setpoint 100
actuator_motors 100
actuator_servos 100
battery_status 1000
"""


def figure(**kw) -> None:
    print("FIGURE " + json.dumps(kw), flush=True)


class HeartbeatListener:
    """A UDP listener (a stand-in for QGroundControl) counting the vehicle's HEARTBEATs it is sent."""

    def __init__(self, sysid: int) -> None:
        self.sysid = sysid
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.url = f"udp:127.0.0.1:{self.sock.getsockname()[1]}"
        self.heartbeats = 0
        self._codec = MavCodec(254, 1)
        self._stop = False
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self) -> None:
        while not self._stop:
            try:
                data, _ = self.sock.recvfrom(65535)
            except socket.timeout:
                continue
            for m in self._codec.parse(data):
                if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == self.sysid:
                    self.heartbeats += 1

    def close(self) -> None:
        self._stop = True
        self.t.join(2)
        self.sock.close()


@pytest.fixture(scope="module", params=BAUDS, ids=lambda b: f"boot{b}")
def px4_serial(request, tmp_path_factory):
    """Real PX4 (`sitl up --autopilot px4`, real time) with one serial MAVLink instance on a throttled line at
    the parameter's baud rate: one boot per baud rate, so that each boot flies once (a second flight in one
    boot can be refused: after a flow-only landing PX4's EKF2 may reset its position uncertainty above
    COM_POS_FS_EPH, docs/px4-findings.md)."""
    baud = request.param
    held = []
    n = take_instance()
    while n > 100:   # `sitl up --autopilot px4` takes instances 0..100
        held.append(n)
        n = take_instance()
    for k in held:
        release_instance(k)
    tmp = tmp_path_factory.mktemp(f"px4serial{baud}")
    # a small flight log: PX4's logger takes its topics from ./etc/logging/logger_topics.txt instead of
    # SDLOG_PROFILE (SITL's default profile writes 9-14 MB for the paper flight: 30 minutes at 57600 baud).
    # PX4 links ROOTFS/etc to the build's etc, which is only read: give it an etc of links plus logging/
    etc = tmp / f"px4root{n}" / "etc"
    etc.mkdir(parents=True)
    for entry in (PX4_DIR / "etc").iterdir():
        (etc / entry.name).symlink_to(entry)
    topics = etc / "logging" / "logger_topics.txt"
    topics.parent.mkdir()
    topics.write_text(LOGGER_TOPICS)
    line = None
    try:
        with Px4Loop(tmp, n) as lp:
            line = ThrottledLine(baud)
            start_px4_serial(lp.rootfs, n, line.px4_dev, baud)
            yield lp, n, baud, line, tmp
            lp.stop()
    finally:
        if line is not None:
            line.close()
        release_instance(n)


def _cli(*args: str, timeout_s: float = 300.0) -> tuple[int, str, str, float]:
    t0 = time.monotonic()
    p = subprocess.run(CLI + list(args), capture_output=True, text=True, env=env(), timeout=timeout_s)
    return p.returncode, p.stdout, p.stderr, time.monotonic() - t0


def test_params_pull_and_push_over_one_serial_port(px4_serial):
    lp, n, baud, line, tmp = px4_serial
    url = f"serial:{line.gcs_dev}:{baud}"
    qgc = HeartbeatListener(n + 1)
    try:
        b0, t0 = line.bytes["px4_to_gcs"], time.monotonic()
        rc, out, err, pull_s = _cli("params", "pull", "--url", url, "--forward", qgc.url, "--json",
                                    "-o", str(tmp / f"pulled-{baud}.params"))
        assert rc == 0, err[-2000:]
        rate = (line.bytes["px4_to_gcs"] - b0) / (time.monotonic() - t0)
        d = json.loads(out)
        n_params = d["n_params"]
        assert n_params >= 800, d.keys()
        assert qgc.heartbeats >= 2, "the --forward listener saw no heartbeats of the vehicle"
        assert rate <= line.rate_B_s * 1.02, f"the line passed {rate:.0f} B/s, more than {line.rate_B_s:.0f}"
        # a verified push of a file that changes one value, then read back
        text = PARAMS.read_text().splitlines()
        new_val = "0.1234" if baud == 57600 else "0.1111"
        changed = [("\t".join(r.split("\t")[:3] + [new_val] + r.split("\t")[4:]) if r.split("\t")[2:3] == ["MPC_XY_VEL_MAX"] else r)
                   for r in text]
        assert changed != text, "MPC_XY_VEL_MAX is not in the generated file"
        f = tmp / f"push-{baud}.params"
        f.write_text("\n".join(changed) + "\n")
        rc, out, err, push_s = _cli("params", "push", str(f), "--url", url, "--backup-dir", str(tmp), "--json")
        assert rc == 0, err[-2000:]
        p = json.loads(out)
        assert p["status"] == "done" and "MPC_XY_VEL_MAX" in p["verified"], p
        rc, out, err, diff_s = _cli("params", "diff", str(f), "vehicle", "--url", url, "--json")
        assert rc in (0, 1), err[-2000:]
        assert not [c for c in json.loads(out)["changed"] if c["name"] == "MPC_XY_VEL_MAX"]   # read back equal
        # and the generated file back, as the flights expect it
        rc, out, err, restore_s = _cli("params", "push", str(PARAMS), "--url", url, "--backup-dir", str(tmp), "--json")
        assert rc == 0 and json.loads(out)["status"] == "done", err[-2000:]
        figure(test="params", baud=baud, pull_s=round(pull_s, 2), push_s=round(push_s, 2), n_params=n_params,
               pull_line_B_s=round(rate), limit_B_s=line.rate_B_s, forward_heartbeats=qgc.heartbeats,
               line_frames_dropped=dict(line.frames_dropped),
               load=open("/proc/loadavg").read().split()[:3])
    finally:
        qgc.close()


LOG_SECONDS = 60.0


def _log_rate(url: str, seconds: float, out) -> tuple[int, float, int, bool]:
    """(bytes of the newest log received, seconds, its size, whether it came whole) downloading it to ``out``
    over ``url`` with the project's downloader (``download_log``, as ``logs download`` runs it) for at most
    ``seconds``."""
    from tricopter_gcs.errors import LinkError
    from tricopter_gcs.link.log_download import download_log, list_logs
    from tricopter_gcs.link.router import open_routed_link

    got = [0]
    with open_routed_link(url, heartbeat_timeout_s=10.0) as link:
        entry = max(list_logs(link), key=lambda e: (e.time_utc_s, e.id))
        t0 = time.monotonic()
        try:
            download_log(link, entry, out, timeout_s=seconds, progress=lambda n, size: got.__setitem__(0, n))
            done = True
        except LinkError:
            done = False
        dt = time.monotonic() - t0
    return got[0], dt, entry.size_bytes, done


def test_paper_plan_over_one_serial_port(px4_serial):
    """hover-test with --url serial:DEV:BAUD (both links through the router) and a --forward listener: every
    gate passes, the parameter gate by a real comparison over the same port, the flight passes, the log comes
    (the flight's log, kept small by a logger topics file, is then downloaded over the same port for up to
    LOG_SECONDS and its rate measured: PX4 SITL cannot see a serial port's free space and sends each request's
    LOG_DATA faster than the line carries; the downloader's windows keep that within the line's buffer)."""
    lp, n, baud, line, tmp = px4_serial
    url = f"serial:{line.gcs_dev}:{baud}"
    out = tmp / f"hover-{baud}"
    qgc = HeartbeatListener(n + 1)
    try:
        extra = ["--no-log"]   # the log comes after, measured on its own (below)
        rc, out_s, err, wall = _cli("hover-test", "paper", "--url", url, "--forward", qgc.url, "--params", str(PARAMS),
                                    "--yes", "--out", str(out), "--json", "--no-plots", *extra, timeout_s=800)
        d = json.loads(out_s) if out_s.strip() else {}
        failed = [(g["gate"], g["detail"]) for g in d.get("gates", []) if not g["passed"]]
        print(f"hover-test at {baud}: rc {rc}, {d.get('status')}: failed gates {failed}; abort {d.get('abort')}",
              flush=True)
        print("FIGURE " + json.dumps({"test": "hover-run", "baud": baud, "rc": rc, "wall_s": d.get("wall_s"),
                                      "line_frames_dropped": line.frames_dropped,
                                      "link": (d.get("figures") or {}).get("link")}), flush=True)
        assert rc == 0, (rc, d.get("status"), failed, d.get("abort"), d.get("message"), err[-1500:])
        gates = {g["gate"]: g for g in d["gates"]}
        assert all(g["passed"] and not g.get("skipped") for g in gates.values()), gates
        # compared over the same port (no override flag): SITL lacks the file's hardware PWM rows, named apart
        detail = gates["parameters"]["detail"]
        assert detail.startswith("vehicle parameters equal") and "not on this vehicle" in detail, detail
        assert gates["operator"]["detail"] == "--yes given"   # a serial port is not taken for a simulation
        assert qgc.heartbeats >= 5
        link = d["figures"]["link"]
        assert link["error"] is None and link["frames_dropped"] == 0
        ev = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
        rates = [e for e in ev if e["kind"] == "stream_rates"][0]
        periods = [e for e in ev if e["kind"] == "gate_periods"][0]
        fig = dict(test="hover", baud=baud, gates_wall_s=round(d["wall_s"]["gates"], 2),
                   connect_wall_s=round(d["wall_s"]["connect"], 2), flight_wall_s=round(d["wall_s"]["flight"], 2),
                   stream_B_s=rates["bytes_per_s"], rates_hz=rates["rates_hz"],
                   periods_s={k: (round(v, 3) if v else v) for k, v in periods.items() if k not in ("t_s", "kind")},
                   link_rx_B_s=link["rx_B_s"], bytes_from_vehicle=link["bytes_from_vehicle"],
                   forward_heartbeats=qgc.heartbeats, n_criteria=d["n_criteria"],
                   load=open("/proc/loadavg").read().split()[:3])
        got, dt, size, done = _log_rate(url, LOG_SECONDS, tmp / f"flight-{baud}.ulg")
        assert got > 0
        assert got / dt <= line.rate_B_s * 1.02
        if baud == 57600:  # 45 % of the line measured idle (PX4's streams share it); one request at a time: 2.4 %
            assert got / dt >= 0.25 * line.rate_B_s, (got, dt, line.rate_B_s)
        fig.update(log_size=size, log_bytes=got, log_s=round(dt, 1), log_B_s=round(got / dt), log_whole=done)
        figure(**fig, limit_B_s=line.rate_B_s, line_frames_dropped=line.frames_dropped,
               abort=d.get("abort"))
    finally:
        qgc.close()
