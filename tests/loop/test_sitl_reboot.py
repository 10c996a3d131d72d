"""`tricopter-gcs sitl reboot`: the power switch of a `sitl up` loop.

The channel's answers drive the command's exit code and last line (the loop's end is the real
`sitl_up._serve_request` on a real UDP socket, with a stand-in loop whose reboot is scripted); without a PX4
loop the command reboots the reference vehicle over MAVLink. The real-PX4 power cycle itself is flown in
tests/loop/test_journey_px4.py (between the two flights) and its refusal while a ground tool holds the port
is checked there too."""
from __future__ import annotations

import signal
import subprocess
import threading

import pytest

from harness import process
from harness.paths import CLI, env
from harness.process import READY_TIMEOUT_S

pytestmark = [pytest.mark.loop]


class _Loop:
    """Stand-in for sitl_bridge.px4_loop.Px4Loop: ``reboot`` says two things and then does ``outcome``."""

    def __init__(self, outcome):
        self.outcome = outcome
        self.said: list[str] = []
        self.say = self.said.append
        self.report = {"boots": 2, "px4_pid": 11}

    def reboot(self):
        self.say("stopping PX4 (power off)")
        self.say("booting PX4 again on its stored parameters")
        if isinstance(self.outcome, BaseException):
            raise self.outcome
        return dict(self.report, boots=3, px4_pid=12, reboots=1, verify_push={"status": self.outcome})


def _reboot_with(loop, instance, *extra):
    from sitl_bridge.supervisor import Supervisor
    from tricopter_gcs.cli import sitl_up

    sup = Supervisor(instance)
    raised: list[BaseException] = []

    def serve():
        req = sup.poll(30.0)
        assert req is not None
        try:
            sitl_up._serve_request(loop, sup, instance, *req)
        except BaseException as exc:  # the loop's end re-raises a failed reboot (sitl up then stops)
            raised.append(exc)

    t = threading.Thread(target=serve)
    t.start()
    try:
        p = subprocess.run(CLI + ["sitl", "reboot", "--instance", str(instance), *extra], env=env(),
                           capture_output=True, text=True, timeout=60)
    finally:
        t.join(30)
        sup.close()
    return p, raised


def test_a_done_reboot_exits_0_and_says_it_was_checked(loop_instance):
    p, raised = _reboot_with(_Loop("nothing_to_do"), loop_instance)
    assert p.returncode == 0, p.stderr
    assert not raised
    assert "PX4 ready again (boot 3, pid 12)" in p.stdout and "(nothing_to_do)" in p.stdout
    assert "sitl reboot: stopping PX4 (power off)" in p.stderr  # the loop's progress reaches the command
    assert "sitl reboot: booting PX4 again" in p.stderr


def test_a_refused_reboot_exits_2_with_the_loops_reason_and_the_loop_goes_on(loop_instance):
    from tricopter_gcs.errors import InputError

    why = "reboot refused: the vehicle is armed (land and disarm first); nothing was changed"
    p, raised = _reboot_with(_Loop(InputError(why)), loop_instance)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines()[-1] == f"tricopter-gcs: error: {why}"
    assert not raised  # refused: the loop serves on


def test_a_failed_reboot_exits_3_and_stops_the_loop(loop_instance):
    from tricopter_gcs.errors import LinkError

    why = "PX4 (instance 1) sent no heartbeat within 120 s"
    p, raised = _reboot_with(_Loop(LinkError(why)), loop_instance)
    assert p.returncode == 3
    assert p.stderr.strip().splitlines()[-1] == f"tricopter-gcs: error: {why}"
    assert len(raised) == 1 and str(raised[0]) == why  # PX4 is down: sitl up ends with the same reason


def test_an_unknown_request_is_refused_by_name(loop_instance):
    from sitl_bridge.supervisor import Supervisor, request
    from tricopter_gcs.cli import sitl_up
    from tricopter_gcs.errors import InputError

    sup = Supervisor(loop_instance)
    t = threading.Thread(target=lambda: sitl_up._serve_request(_Loop("done"), sup, loop_instance, *sup.poll(10.0)))
    t.start()
    try:
        with pytest.raises(InputError, match="unknown request 'halt': expected reboot or status"):
            request(loop_instance, "halt", 10.0)
    finally:
        t.join(10)
        sup.close()


def test_a_second_loop_on_the_instance_is_refused_at_once(loop_instance):
    from sitl_bridge.supervisor import Supervisor
    from tricopter_gcs.errors import LinkError

    first = Supervisor(loop_instance)
    try:
        with pytest.raises(LinkError, match=f"is another 'sitl up --instance {loop_instance}' running"):
            Supervisor(loop_instance)
    finally:
        first.close()


def test_without_a_px4_loop_the_reference_vehicle_reboots_over_mavlink(tmp_path, loop_instance):
    from tricopter_gcs.link.connection import open_link

    n = str(loop_instance)
    err = tmp_path / "up.err"
    (tmp_path / "start.params").write_text("1\t1\tMPC_XY_VEL_MAX\t4.0\t9\n")
    with open(err, "w") as fh:
        up = process.start(CLI + ["sitl", "up", "--instance", n, "--rootfs", str(tmp_path / "rootfs"),
                                  "--px4-params", "start.params"], cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=fh)
    try:
        process.wait_ready_line(up, lambda: err.read_text(errors="replace"), READY_TIMEOUT_S)

        def cli(*args):
            p = subprocess.run(CLI + list(args), env=env(), capture_output=True, text=True, timeout=120, cwd=tmp_path)
            assert p.returncode == 0, p.stderr
            return p

        assert cli("params", "show", "MPC_XY_VEL_MAX", "--instance", n).stdout.split()[1] == "4.0"  # the start's
        cli("params", "set", "MPC_XY_VEL_MAX", "3.5", "--instance", n)
        p = cli("sitl", "reboot", "--instance", n)
        assert "rebooted over MAVLink and is back" in p.stdout
        assert "no PX4 loop there" in p.stderr
        # the reboot came up on the stored value, not on the start's file (PX4's loop keeps parameters.bson)
        assert cli("params", "show", "MPC_XY_VEL_MAX", "--instance", n).stdout.split()[1] == "3.5"
        with open_link(f"udpin:127.0.0.1:{14550 + loop_instance}", heartbeat_timeout_s=30):
            pass  # and it keeps talking after the reboot
        assert up.poll() is None  # the loop itself went on
    finally:
        process.stop(up, signal.SIGINT, 60.0, read=False)
