"""`sitl up --autopilot px4` is ready only when configured (issue 27): the configuration boot stores the
parameters before PX4 is stopped, the flight boot starts from them, and a boot that lost them is restarted.

The BSON reader is tested on hand-made files; the start-up on the real PX4 v1.16.0 SITL (skips without it)."""
from __future__ import annotations

import struct

import pytest

from harness.paths import PX4_DIR
from harness.px4_harness import PX4_TIMEOUT, needs_px4
from sitl_bridge.px4_process import read_parameters_bson, unsaved


def bson(items: dict) -> bytes:
    body = b""
    for name, v in items.items():
        if isinstance(v, int):
            body += b"\x10" + name.encode() + b"\0" + struct.pack("<i", v)
        else:
            body += b"\x01" + name.encode() + b"\0" + struct.pack("<d", v)
    return struct.pack("<i", len(body) + 5) + body + b"\0"


def test_bson_reader_reads_px4_ints_and_floats(tmp_path):
    p = tmp_path / "parameters.bson"
    p.write_bytes(bson({"EKF2_HGT_REF": 0, "MC_ROLLRATE_P": struct.unpack("<f", struct.pack("<f", 0.041088))[0],
                        "SYS_AUTOSTART": 10016}))
    d = read_parameters_bson(p)
    assert d == {"EKF2_HGT_REF": 0, "MC_ROLLRATE_P": pytest.approx(0.041088, rel=1e-6), "SYS_AUTOSTART": 10016}
    assert isinstance(d["EKF2_HGT_REF"], int) and isinstance(d["MC_ROLLRATE_P"], float)


@pytest.mark.parametrize("cut", [0, 3, 4, 10, -1])
def test_bson_reader_refuses_a_file_being_written(tmp_path, cut):
    full = bson({"EKF2_HGT_REF": 0, "SDLOG_MODE": 0})
    p = tmp_path / "parameters.bson"
    p.write_bytes(full[:cut] if cut >= 0 else full[:-1] + b"\x07")  # short, or not ending in the terminator
    assert read_parameters_bson(p) is None
    assert read_parameters_bson(tmp_path / "absent.bson") is None


def test_unsaved_compares_floats_as_float32_and_names_every_difference():
    f = struct.unpack("<f", struct.pack("<f", 0.1))[0]  # what PX4 stores for 0.1 (widened float32)
    stored = {"A": 1, "B": f, "C": 2}
    assert unsaved(stored, {"A": 1, "B": 0.1, "C": 2}) == []
    assert unsaved(stored, {"A": 2, "B": 0.1, "C": 2}) == ["A"]
    assert unsaved(stored, {"A": 1, "B": 0.1000001, "C": 2}) == ["B"]  # a different float32
    assert unsaved(stored, {"A": 1, "D": 5}) == ["D"]  # not stored at all
    assert unsaved(None, {"A": 1, "B": 0.1}) == ["A", "B"]  # no readable file: nothing is stored


def _loop(tmp_path, n):
    from sitl_bridge.px4_process import find_px4_build
    from sitl_bridge.px4_loop import Px4Loop, Px4LoopConfig

    return Px4Loop(Px4LoopConfig(build=find_px4_build(PX4_DIR), rootfs=tmp_path / "rootfs", instance=n,
                                 speed="max", wait_ready=False))


@needs_px4
@PX4_TIMEOUT
@pytest.mark.px4
def test_px4_flight_boot_starts_from_the_stored_configuration(tmp_path, loop_instance):
    from sitl_bridge.px4_process import wait_saved
    from tricopter_gcs.px4.param_file import parse_param_text

    loop = _loop(tmp_path, loop_instance)
    try:
        rep = loop.start()
        desired, _ = parse_param_text((tmp_path / "rootfs" / "tricopter-gcs-applied.params").read_text(), "applied")
        # the configuration boot was stopped only after parameters.bson held every value it set
        assert rep["stores"][0]["missing"] == [] and rep["stores"][0]["checked"] == rep["configure_push"]["verified"] > 40
        assert rep["stores"][0]["ack"] == 0  # MAV_CMD_PREFLIGHT_STORAGE accepted
        # so the flight boot had nothing to set: its boot-time parameters (EKF2_HGT_REF, SDLOG_MODE,
        # SYS_HAS_GPS) were the generated ones from the start
        assert rep["boots"] == 2 and rep["verify_push"]["status"] == "nothing_to_do"
        assert "reboots_for_lost_configuration" not in rep
        # PX4 stores only values that differ from its defaults: every stored one of the file is the file's, and
        # the boot-time three (not 10016's defaults) are among them
        stored = read_parameters_bson(tmp_path / "rootfs" / "parameters.bson")
        common = {n: desired[n].value for n in desired if n in stored}
        assert {"EKF2_HGT_REF", "SDLOG_MODE", "SYS_HAS_GPS"} <= set(common) and len(common) > 40
        assert wait_saved(tmp_path / "rootfs" / "parameters.bson", common, timeout_s=0) == []
    finally:
        loop.stop()


@needs_px4
@PX4_TIMEOUT
@pytest.mark.px4
def test_px4_boot_that_lost_its_configuration_is_restarted_not_ready(tmp_path, loop_instance):
    """The configuration boot's store is undone (parameters.bson removed once PX4 is stopped, as a SIGKILL
    before PX4's save would leave it; removed before the stop, PX4's own autosave may write it again): the
    flight boot finds PX4 on its defaults, sets them again, stores them, and restarts PX4 once more, whose
    verify push then finds nothing to do."""
    import sitl_bridge.px4_loop as L

    loop = _loop(tmp_path, loop_instance)
    real_store, real_halt = L.Px4Loop._store, L.Px4Loop._halt_px4
    calls = []

    def record(self, link, desired, names, what):
        calls.append(what)
        real_store(self, link, desired, names, what)

    def lose_first(self):
        real_halt(self)
        if calls == ["configure_push"] and not getattr(self, "_lost_once", False):
            self._lost_once = True
            for f in ("parameters.bson", "parameters_backup.bson"):
                (self.rootfs / f).unlink(missing_ok=True)

    loop._store = record.__get__(loop)
    loop._halt_px4 = lose_first.__get__(loop)
    try:
        rep = loop.start()
        assert calls == ["configure_push", "verify_push 1"]
        assert rep["boots"] == 3 and rep["verify_push"]["status"] == "nothing_to_do"
        lost = rep["reboots_for_lost_configuration"]
        assert len(lost) == 1 and {"EKF2_HGT_REF", "SDLOG_MODE", "SYS_HAS_GPS"} <= set(lost[0])
    finally:
        loop.stop()
