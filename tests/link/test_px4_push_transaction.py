"""The push transaction against real PX4 v1.16.0 SITL (issue 27): the generated file through the loopback relay
at 30 packets/s towards PX4 (no loss) succeeds, and a SIGINT mid-apply rolls PX4 back bit for bit (every
parameter PX4 lists, raw values compared before and after). One PX4 boot (bridge in lockstep, airframe 10016)."""
from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from harness.paths import CLI, GENERATED_PARAMS, PX4_DIR, env
from sitl_bridge.px4_process import Px4Process, find_px4_build, gcs_port
from sitl_bridge.vehicle.relay import Relay
from tricopter_gcs.link.connection import open_link
from tricopter_gcs.link.param_pull import pull, read_params
from tricopter_gcs.px4.param_codec import encode_bits

HAVE_PX4 = (PX4_DIR / "bin" / "px4").is_file()
pytestmark = [pytest.mark.px4, pytest.mark.timeout(900),
              pytest.mark.skipif(not HAVE_PX4, reason=f"no PX4 SITL build at {PX4_DIR}")]


def _raw_state(url: str, also: tuple[str, ...] = ()) -> dict[str, bytes]:
    """Every parameter PX4 lists, and ``also`` by name (PX4 lists only the parameters in use, and which are
    in use can change with CA_AIRFRAME and back: a value is what counts), as raw bytes."""
    with open_link(url, heartbeat_timeout_s=30) as link:
        ps = pull(link).params
        extra = [n for n in also if n not in ps]
        if extra:
            found, _ = read_params(link, extra)
            ps = ps.updated(found.values())
        return {p.name: encode_bits(p.value, p.type) for p in ps.values()}


def test_px4_slow_link_push_succeeds_and_sigint_mid_apply_rolls_back(tmp_path, loop_instance, capsys):
    n = loop_instance
    bridge = subprocess.Popen([sys.executable, "-m", "tricopter_gcs.cli", "sitl", "bridge", "--instance", str(n),
                               "--speed", "max", "--no-log", "--sessions", "1"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, env=env())
    px4 = Px4Process(find_px4_build(str(PX4_DIR)), tmp_path / "rootfs", n)
    px4.start()
    figures = []
    try:
        # PX4 answers its ground-station port 18570+N towards 14550+N: the relay's back socket is that port
        with Relay(18570 + n, back_port=gcs_port(n), rate_up=30) as rel:
            with open_link(rel.url, heartbeat_timeout_s=120) as link:
                link.recv(types={"PARAM_VALUE"}, timeout_s=2.0)  # let PX4 finish its boot
            old = _raw_state(rel.url)
            # 1. Ctrl-C mid-apply: rolled back, PX4 bit for bit as before
            t0 = time.monotonic()
            p = subprocess.Popen([*CLI, "params", "push", str(GENERATED_PARAMS), "--url", rel.url, "--backup-dir",
                                  str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                 env=env())
            # 25 PARAM_SETs (id 23) on their way: the apply is under way
            while p.poll() is None and rel.up_ids.get(23, 0) < 25:
                time.sleep(0.005)
            p.send_signal(signal.SIGINT)
            out, err = p.communicate(timeout=600)
            figures.append(f"SIGINT mid-apply: exit {p.returncode} in {time.monotonic() - t0:.1f} s")
            assert p.returncode == 130, err
            last = err.strip().splitlines()[-1]
            assert "interrupted (SIGINT) during apply; rolled back to the backup" in last, last
            after = _raw_state(rel.url, also=tuple(old))
            assert {k: after.get(k) for k in old} == old
            # 2. the slow link alone: pushed and verified, then nothing to do
            t0 = time.monotonic()
            p = subprocess.run([*CLI, "params", "push", str(GENERATED_PARAMS), "--url", rel.url, "--backup-dir",
                                str(tmp_path)], capture_output=True, text=True, timeout=600, env=env())
            figures.append(f"30 pkt/s push: exit {p.returncode} in {time.monotonic() - t0:.1f} s: "
                           f"{p.stdout.splitlines()[0] if p.stdout else p.stderr[-300:]}")
            assert p.returncode == 0, p.stderr
            p2 = subprocess.run([*CLI, "params", "push", str(GENERATED_PARAMS), "--url", rel.url],
                                capture_output=True, text=True, timeout=600, env=env())
            assert p2.returncode == 0 and p2.stdout.splitlines()[-1].startswith("nothing to do"), p2.stdout
            figures.append(f"relay: {rel.stats}")
    finally:
        px4.stop()
        bridge.kill()
        bridge.wait(timeout=30)
        with capsys.disabled():
            print("\n" + "\n".join(figures))
