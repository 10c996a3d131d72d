"""Which log rows the model comparison uses (`analysis.flight_data.prepare`): only rows in the air, found
on a synthetic PX4-like log where the answer is known.

Two bugs seen on real PX4 v1.16.0 SITL logs, both pinned here:
- PX4's land detector clears "landed" during the spool-up, about a second before the lift-off; the feet
  still carry the weight then, and those rows made the hover fits and residuals wrong (sf_z RMS 0.66-0.85
  m/s^2, Jxx 19x). The estimated height above the arming point must show the lift-off.
- At full-rate logging some actuator intervals hold no IMU sample; eroding the airborne mask around each
  of those gaps kept 8 of 9,000 rows."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tricopter_gcs.analysis.flight_data import LIFTOFF_HEIGHT_M, prepare
from tricopter_gcs.analysis.ulog_loader import ULogData
from tricopter_gcs.io import load_vehicle

RATE_HZ = 250.0
T_ARM, T_NOT_LANDED, T_LIFTOFF, T_TOUCHDOWN, T_DISARM = 1.0, 2.0, 3.0, 8.0, 9.0


def _log(gap_every: int = 0, with_position: bool = True, start_s: float = 0.0) -> ULogData:
    t = np.arange(0.0, 10.0, 1.0 / RATE_HZ)
    thrust = np.where((t > T_ARM) & (t < T_DISARM), 0.55, 0.0)
    climb = np.clip((t - T_LIFTOFF) / 1.0, 0.0, 1.0) * 0.45
    sink = np.clip((T_TOUCHDOWN - t) / 1.0, 0.0, 1.0)
    z = -climb * sink  # NED: up is negative; 0.45 m between lift-off + 1 s and touchdown - 1 s
    imu_t = t + 0.001
    keep = np.ones(len(t), dtype=bool)
    if gap_every:
        keep[::gap_every] = False  # actuator intervals with no IMU sample in them
    zeros = np.zeros(len(t))
    topics = {
        "actuator_motors": {"t_s": t, **{f"control[{i}]": thrust for i in range(3)}},
        "actuator_servos": {"t_s": t, "control[0]": zeros + 0.17},
        "sensor_combined": {"t_s": imu_t[keep], "accelerometer_m_s2[0]": zeros[keep],
                            "accelerometer_m_s2[1]": zeros[keep], "accelerometer_m_s2[2]": zeros[keep] - 9.81,
                            **{f"gyro_rad[{i}]": zeros[keep] for i in range(3)}},
        "vehicle_angular_velocity": {"t_s": t, **{f"xyz[{i}]": zeros for i in range(3)}},
        "vehicle_status": {"t_s": np.array([0.0, T_ARM, T_DISARM]), "arming_state": np.array([1, 2, 1])},
        "vehicle_land_detected": {"t_s": np.array([0.0, T_NOT_LANDED, T_TOUCHDOWN + 0.5]),
                                  "landed": np.array([1, 0, 1]), "maybe_landed": np.array([1, 0, 1])},
    }
    if with_position:
        topics["vehicle_local_position"] = {"t_s": t, "z": z, "vx": zeros, "vy": zeros, "vz": np.gradient(z, t)}
    if start_s:  # the log begins later (a log that starts in flight: armed and in the air from its first row)
        for top in topics.values():
            k = top["t_s"] >= start_s
            if len(top["t_s"]) <= 3:  # the state topics: their state at start_s as the first row
                k[np.searchsorted(top["t_s"], start_s, side="right") - 1] = True
            for f in list(top):
                top[f] = top[f][k]
    return ULogData(path=Path("synthetic.ulg"), topics=topics, initial_parameters={}, changed_parameters=[], info={})


def _air_span(fd) -> tuple[float, float, int]:
    t = fd.t[fd.air]
    return float(t[0]), float(t[-1]), int(fd.air.sum())


def test_rows_before_the_lift_off_are_not_in_the_air():
    fd = prepare(_log(), load_vehicle())
    t0, t1, n = _air_span(fd)
    # z passes LIFTOFF_HEIGHT_M above the arming height at T_LIFTOFF + 0.05/0.45 s; then the 0.5 s margin
    t_up = T_LIFTOFF + LIFTOFF_HEIGHT_M / 0.45
    t_down = T_TOUCHDOWN - LIFTOFF_HEIGHT_M / 0.45
    assert t0 == pytest.approx(t_up + 0.5, abs=2 / RATE_HZ)
    assert t1 == pytest.approx(t_down - 0.5, abs=2 / RATE_HZ)
    assert n == pytest.approx((t_down - t_up - 1.0) * RATE_HZ, abs=3)
    # the land detector alone would have let in the second on the ground after T_NOT_LANDED
    assert not fd.air[(fd.t > T_NOT_LANDED) & (fd.t < T_LIFTOFF)].any()


def test_without_a_local_position_the_land_detector_decides():
    fd = prepare(_log(with_position=False), load_vehicle())
    t0, t1, _ = _air_span(fd)
    assert t0 == pytest.approx(T_NOT_LANDED + 0.5, abs=2 / RATE_HZ)
    assert t1 == pytest.approx(T_TOUCHDOWN + 0.5 - 0.5, abs=3 / RATE_HZ)  # "landed" 0.5 s after touchdown


def test_intervals_without_an_imu_sample_drop_only_themselves():
    full = prepare(_log(), load_vehicle())
    gappy = prepare(_log(gap_every=37), load_vehicle())
    missing = int((full.air & ~np.all(np.isfinite(gappy.acc), axis=1)).sum())
    assert missing > 10  # the gaps fall inside the airborne stretch
    assert int(gappy.air.sum()) == int(full.air.sum()) - missing


def test_a_log_that_starts_in_the_air_keeps_its_flight():
    # begins at 5 s: armed, not landed, at 0.45 m; nothing to climb above, the land detector decides
    fd = prepare(_log(start_s=5.0), load_vehicle())
    t0, t1, _ = _air_span(fd)
    assert t0 == pytest.approx(5.0 + 0.5, abs=3 / RATE_HZ)
    assert t1 == pytest.approx(T_TOUCHDOWN + 0.5 - 0.5, abs=3 / RATE_HZ)  # "landed" 0.5 s after touchdown
