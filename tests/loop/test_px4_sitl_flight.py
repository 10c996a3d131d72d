"""Issue 9 (with 13): real PX4 v1.16.0 SITL, configured only by the toolkit (`sitl up --autopilot px4`: the
generated configuration pushed over MAVLink, restart, EKF origin), arms on flow and range, takes off to
0.45 m, holds 30 s, lands and disarms. Judged on the bridge's ground truth, not on PX4's own estimate."""
from __future__ import annotations

import bisect
import math

import pytest

from harness.px4_harness import PX4_TIMEOUT, SitlUp, Pilot, deg, ground_truth, needs_px4, touchdown, window, yaw_rate_fit

pytestmark = [PX4_TIMEOUT, needs_px4, pytest.mark.px4]

HOLD_S = 30.0
TARGET_M = 0.45


def test_generated_configuration_flies_real_px4_indoors(tmp_path, loop_instance):
    with SitlUp(tmp_path, loop_instance, "px4") as up:
        pilot = Pilot(up.url)
        try:
            f = pilot.takeoff_hold_land(HOLD_S)
            pilot.wait_s(2.0)  # on the ground, disarmed: nothing may move any more
        finally:
            pilot.close()
        summary = up.stop()
    assert summary["configure_push"]["status"] == "done"
    assert summary["verify_push"]["status"] == "nothing_to_do"  # everything stuck across the restart
    gt = ground_truth(up.rootfs)
    t_hold0 = f.t_hold_start + 3.0  # the climb's overshoot settles first
    h = [-z for z in window(gt, t_hold0, f.t_land_cmd, "z_m")]
    assert len(h) > 0.9 * (f.t_land_cmd - t_hold0) / 0.004
    mean_h = sum(h) / len(h)
    print(f"hold: true height mean {mean_h:.4f} m, min {min(h):.4f}, max {max(h):.4f}")
    assert abs(mean_h - TARGET_M) < 0.05
    assert max(abs(x - TARGET_M) for x in h) < 0.10
    x, y = window(gt, t_hold0, f.t_land_cmd, "x_m"), window(gt, t_hold0, f.t_land_cmd, "y_m")
    drift = max(math.hypot(a - x[0], b - y[0]) for a, b in zip(x, y))
    print(f"hold: horizontal drift {drift:.4f} m")
    assert drift < 0.10
    t = window(gt, t_hold0, f.t_land_cmd, "t_s")
    yaw_rate = yaw_rate_fit(t, window(gt, t_hold0, f.t_land_cmd, "yaw_rad"))
    print(f"hold: yaw drift {yaw_rate:+.5f} rad/s")
    assert abs(yaw_rate) < 0.01
    # PX4's heading against the true one: the EKF origin's declination (PX4's world magnetic model) must match
    # the bridge's Earth field (measured: 0.016 rad with the paper's lab as origin, 0.077 rad with Zurich)
    gt_t, gt_yaw = gt["t_s"], gt["yaw_rad"]
    errs = sorted(abs(math.remainder(y - gt_yaw[bisect.bisect_left(gt_t, t)], 2 * math.pi))
                  for t, y in pilot.f.est_yaw if t_hold0 <= t <= f.t_land_cmd)
    print(f"hold: |PX4 heading - true heading| median {errs[len(errs) // 2]:.4f} rad over {len(errs)} samples")
    assert len(errs) > 100 and errs[len(errs) // 2] < 0.03
    # landing: touchdown, then nothing: no bounce, no slide, no tip, disarmed on the ground
    i = touchdown(gt, f.t_land_cmd)
    t_td = gt["t_s"][i]
    near = [k for k, tt in enumerate(gt["t_s"]) if t_td - 0.2 <= tt <= t_td + 0.5]
    roll = max(abs(deg(gt["roll_rad"][k])) for k in near)
    pitch = max(abs(deg(gt["pitch_rad"][k])) for k in near)
    after = range(i, len(gt["t_s"]))
    bounce = max(-(gt["z_m"][k] - gt["z_m"][0]) for k in after)
    slide = max(math.hypot(gt["x_m"][k] - gt["x_m"][i], gt["y_m"][k] - gt["y_m"][i]) for k in after)
    print(f"touchdown at {t_td:.2f} s: roll {roll:.1f} deg, pitch {pitch:.1f} deg, bounce {bounce:.3f} m, "
          f"slide {slide:.3f} m; disarmed at {f.t_disarmed:.2f} s")
    assert roll < 15 and pitch < 15
    assert bounce < 0.05
    assert slide < 0.05
    assert f.t_disarmed is not None and f.t_disarmed > t_td
    assert gt["armed"][-1] == 0
    assert f.acks["land"] == "ACCEPTED"
