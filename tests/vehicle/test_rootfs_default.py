"""The default rootfs of `sitl vehicle` / `sitl up` (the reference vehicle's and real PX4's state: saved
parameters, flight logs, ground truth) is per user in the XDG state folder, never the current folder."""
from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from harness.paths import CLI, env
from harness.paths import state_home as harness_state_home
from sitl_bridge.rootfs import default_rootfs, state_home
from sitl_bridge.vehicle.app import VehicleConfig


def test_xdg_state_home_is_used_when_set(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "state"))
    ours = tmp_path / "state" / "tricopter-gcs"
    assert VehicleConfig(instance=7).resolved_rootfs() == ours / "reference-rootfs" / "7"  # no loop: a path only
    assert default_rootfs("px4", 3) == ours / "px4-rootfs" / "3"


@pytest.mark.parametrize("xdg", [None, "", "relative/state"])
def test_without_a_usable_xdg_state_home_it_is_home_local_state(monkeypatch, tmp_path, xdg):
    if xdg is None:
        monkeypatch.delenv("XDG_STATE_HOME", raising=False)
    else:
        monkeypatch.setenv("XDG_STATE_HOME", xdg)  # empty or relative: ignored, as the XDG specification says
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert state_home() == tmp_path / "home" / ".local" / "state"
    ours = tmp_path / "home" / ".local" / "state" / "tricopter-gcs"
    assert VehicleConfig().resolved_rootfs() == ours / "reference-rootfs" / "0"
    assert default_rootfs("px4", 12) == ours / "px4-rootfs" / "12"


def test_an_explicit_rootfs_wins(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "state"))
    assert VehicleConfig(instance=2, rootfs=tmp_path / "mine").resolved_rootfs() == tmp_path / "mine"  # no loop


def test_an_unknown_autopilot_has_no_default():
    with pytest.raises(ValueError, match="expected one of reference, px4"):
        default_rootfs("ardupilot", 0)


def test_the_harness_keeps_subprocesses_out_of_the_users_state_folder():
    d = Path(env()["XDG_STATE_HOME"])
    assert d == harness_state_home() and d.is_dir() and d.name.startswith("tricopter-gcs-test-state-")


def test_sitl_vehicle_says_and_creates_its_default_rootfs_not_in_the_current_folder(tmp_path, loop_instance):
    """`sitl vehicle` without --rootfs and without a simulator: the banner names the per-user folder, the folder
    exists, the current folder stays empty, and it gives up on the simulator at once (exit 3)."""
    e = env()
    e["XDG_STATE_HOME"] = str(tmp_path / "state")
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    p = subprocess.run(CLI + ["sitl", "vehicle", "--instance", str(loop_instance), "--connect-timeout-s", "0.2"],
                       cwd=cwd, env=e, capture_output=True, text=True, timeout=300)
    rootfs = tmp_path / "state" / "tricopter-gcs" / "reference-rootfs" / str(loop_instance)
    assert p.returncode == 3, p.stderr
    assert f"; rootfs {rootfs}; " in p.stderr
    assert rootfs.is_dir()
    assert list(cwd.iterdir()) == []
