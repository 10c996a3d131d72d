"""State estimator of the reference vehicle (pure: no I/O).

Stands in for PX4's EKF2 in a flow-only configuration (EKF2_GPS_CTRL 0, EKF2_OF_CTRL 1, range height):
- attitude: a Mahony complementary filter, gyro integration corrected toward the accelerometer's gravity
  direction (roll, pitch) and the magnetometer heading (yaw, with EKF2_MAG_DECL);
- height: a two-state (z, vz) complementary filter driven by the NED specific force, corrected by the range
  finder (tilt compensated) and, while the range finder is unhealthy, by the barometer;
- horizontal velocity: optical flow minus the flow sensor's gyro, times the range (PX4 sign convention:
  forward motion gives +Y flow, motion to the right gives -X flow), rotated by the heading, blended with the
  NED specific force; horizontal position integrates that velocity (dead reckoning, as EKF2 with flow only).

Frames: NED world (origin where the estimator started, z = 0 on the ground), FRD body, scalar-first
quaternion FRD -> NED. Units SI; sensor inputs in the units of the MAVLink messages are converted by the
caller (hPa and gauss are fine as they are: only ratios or differences are used).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

# standard gravity for the specific-force integration (the plant's g may differ slightly; the vertical
# filter's correction absorbs the difference)
from tricopter_gcs.constants import G0_M_S2
from tricopter_gcs.model.frames import euler_to_quat, quat_to_euler, quat_to_rot_frd_to_ned

__all__ = ["EstimatorConfig", "Estimate", "Estimator"]


def _euler(q: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a scalar-first quaternion as plain floats (:attr:`Estimate.euler_rad`)."""
    a = quat_to_euler(q)
    return float(a[0]), float(a[1]), float(a[2])


@dataclass
class EstimatorConfig:
    k_acc_rad_s: float = 1.0          # roll/pitch correction gain toward the accelerometer, at rest
    #: in flight the accelerometer measures the rotor force, not gravity (no drag in the model): its
    #: direction says nothing about tilt while accelerating, so it only corrects very slowly
    k_acc_air_rad_s: float = 0.02
    k_gyro_bias_per_s2: float = 0.2   # gyro-bias learning (Mahony integral) at rest
    k_gyro_bias_air_per_s2: float = 0.3  # ... and in flight from the flow-velocity tilt correction
    #: tilt correction from the flow-velocity innovation (what EKF2's velocity fusion does): a velocity
    #: error growing at a (m/s^2) means a tilt error of a / g
    k_tilt_per_s: float = 2.0
    #: horizontal accelerometer-bias learning from the flow (0: off; the tilt correction absorbs a bias)
    k_acc_bias_per_s2: float = 0.0
    k_mag_rad_s: float = 0.3          # heading correction gain toward the magnetometer
    mag_decl_rad: float = 0.0         # EKF2_MAG_DECL
    z_omega_rad_s: float = 6.0        # vertical filter bandwidth
    z_zeta: float = 0.9
    vxy_k_per_s: float = 6.0          # blend of the flow velocity into the accel-propagated velocity
    flow_timeout_s: float = 0.5
    range_timeout_s: float = 0.5
    flow_min_quality: int = 1         # EKF2_OF_QMIN
    flow_max_rate_rad_s: float = 8.0  # SENS_FLOW_MAXR
    range_min_m: float = 0.0
    range_max_m: float = 1.0e9
    flow_min_height_m: float = 0.08   # SENS_FLOW_MINHGT (flow velocity not used below it, on the ground)
    range_ground_m: float = 0.1       # EKF2_MIN_RNG: range reading (tilt compensated) with the vehicle landed
    noaid_timeout_s: float = 5.0      # EKF2_NOAID_TOUT: inertial dead reckoning allowed without flow


@dataclass
class Estimate:
    """One estimate, the measurement vector ``meas12`` of ``cascade_step`` plus health flags."""

    t_s: float = 0.0
    q: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    pos_ned_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel_ned_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acc_ned_m_s2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rates_frd_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rates_derivative_rad_s2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    euler_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    dist_bottom_m: float = 0.0
    attitude_valid: bool = False
    flow_healthy: bool = False
    range_healthy: bool = False
    xy_valid: bool = False
    z_valid: bool = False
    flow_rate_xy_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(2))
    flow_vel_body_m_s: np.ndarray = field(default_factory=lambda: np.zeros(2))
    flow_quality: int = 0
    ground_truth: bool = False

    def meas12(self) -> np.ndarray:
        r, p, y = self.euler_rad
        return np.array([*self.pos_ned_m, *self.vel_ned_m_s, r, p, y, *self.rates_frd_rad_s])


class Estimator:
    """Feed sensor samples with :meth:`imu`, :meth:`mag`, :meth:`baro`, :meth:`range`, :meth:`flow`
    (times in seconds of vehicle time); read :attr:`est`."""

    def __init__(self, config: EstimatorConfig | None = None) -> None:
        self.cfg = config or EstimatorConfig()
        self.est = Estimate()
        self._t_imu: float | None = None
        self._acc_frd = np.array([0.0, 0.0, -G0_M_S2])
        self._mag_frd: np.ndarray | None = None
        self._mag_ok = False
        self._baro_alt_m: float | None = None
        self._baro_ref_m: float | None = None
        self._t_range = -1e9
        self._t_flow = -1e9
        self._range_m = 0.0
        self._range_in_limits = False
        self._t_z_corr: float | None = None
        self._flow_ok_sample = False
        self._prev_rates = np.zeros(3)
        self._acc_bias_ned = np.zeros(2)  # horizontal specific-force bias (NED), learnt from the flow
        self._kout = np.zeros(6)
        self.gyro_bias = np.zeros(3)
        self._tilt_corr_ned = np.zeros(3)  # rad/s, world frame, set by each flow sample
        self.flow_fault_injected = False
        self.range_fault_injected = False
        #: set by the vehicle while it is landed: zero-velocity updates, as EKF2 does at rest
        self.on_ground = True

    # ------------------------------------------------------------------ inputs
    def imu(self, t_s: float, acc_frd_m_s2: np.ndarray, gyro_frd_rad_s: np.ndarray) -> None:
        e = self.est
        acc = np.array(acc_frd_m_s2, dtype=np.float64)
        gyro = np.array(gyro_frd_rad_s, dtype=np.float64)
        self._acc_frd = acc
        if not e.attitude_valid:
            if self._mag_frd is None:
                self._t_imu = t_s
                return
            self._init_attitude(acc)
        dt = 0.0 if self._t_imu is None else t_s - self._t_imu
        self._t_imu = t_s
        e.t_s = t_s
        if dt <= 0.0 or dt > 0.1:
            e.rates_frd_rad_s = gyro.copy()
            return
        m = self._mag_frd
        have_mag = self._mag_ok
        c = self.cfg
        k_acc = c.k_acc_rad_s if self.on_ground else c.k_acc_air_rad_s
        k_bias = c.k_gyro_bias_per_s2 if self.on_ground else c.k_gyro_bias_air_per_s2
        if not e.flow_healthy or self.on_ground:
            self._tilt_corr_ned[:] = 0.0
        _imu_kernel(e.q, gyro, acc, m if have_mag else _ZERO3, have_mag, k_acc, c.k_mag_rad_s, c.mag_decl_rad, dt,
                    self._acc_bias_ned, e.vel_ned_m_s, e.pos_ned_m, self._kout, self.gyro_bias, k_bias,
                    self._tilt_corr_ned)
        gyro = gyro - self.gyro_bias
        k = self._kout
        e.euler_rad = (float(k[0]), float(k[1]), float(k[2]))
        e.acc_ned_m_s2 = k[3:6].copy()
        e.rates_derivative_rad_s2 = (gyro - self._prev_rates) / dt
        self._prev_rates = gyro
        e.rates_frd_rad_s = gyro
        self._update_health(t_s)
        self._correct_height(t_s)
        if self.on_ground:
            e.pos_ned_m[0:2] -= e.vel_ned_m_s[0:2] * dt  # undo this step's propagation: at rest
            e.vel_ned_m_s[0:2] = 0.0
        elif not e.xy_valid:
            # no position aiding beyond EKF2_NOAID_TOUT: the horizontal estimate is invalid; hold the last
            # position and let the velocity decay rather than integrating the accelerometer forever
            e.vel_ned_m_s[0:2] *= max(0.0, 1.0 - 2.0 * dt)
        e.z_valid = e.range_healthy or self._baro_ref_m is not None

    def mag(self, t_s: float, mag_frd: np.ndarray) -> None:
        self._mag_frd = np.array(mag_frd, dtype=np.float64)
        self._mag_ok = all(math.isfinite(v) for v in mag_frd)

    def baro(self, t_s: float, pressure_alt_m: float) -> None:
        self._baro_alt_m = float(pressure_alt_m)
        if self._baro_ref_m is None:
            self._baro_ref_m = float(pressure_alt_m)

    def range(self, t_s: float, distance_m: float, min_m: float, max_m: float, valid: bool = True) -> None:
        """A downward range reading; ``valid`` False (DISTANCE_SENSOR signal_quality 1, PX4's 0 %) is
        counted as received but not used."""
        if self.range_fault_injected:
            return
        self.cfg.range_min_m, self.cfg.range_max_m = float(min_m), float(max_m)
        if not valid or not (min_m <= distance_m <= max_m):
            self._range_in_limits = False
            return
        self._t_range = t_s
        self._range_m = float(distance_m)
        self._range_in_limits = True
        self.est.dist_bottom_m = float(distance_m)

    def flow(self, t_s: float, integration_time_s: float, flow_xy_rad: tuple[float, float],
             gyro_xy_rad: tuple[float, float] | None, quality: int, distance_m: float | None) -> None:
        if self.flow_fault_injected or integration_time_s <= 0.0:
            return
        e = self.est
        dt = integration_time_s
        fx, fy = flow_xy_rad[0] / dt, flow_xy_rad[1] / dt
        if gyro_xy_rad is None or not all(math.isfinite(g) for g in gyro_xy_rad):
            gx, gy = e.rates_frd_rad_s[0], e.rates_frd_rad_s[1]
        else:
            gx, gy = gyro_xy_rad[0] / dt, gyro_xy_rad[1] / dt
        e.flow_rate_xy_rad_s = np.array([fx, fy])
        e.flow_quality = int(quality)
        ok = quality >= self.cfg.flow_min_quality and abs(fx) < self.cfg.flow_max_rate_rad_s \
            and abs(fy) < self.cfg.flow_max_rate_rad_s
        self._flow_ok_sample = ok
        if not ok:
            return
        self._t_flow = t_s
        d = self._range_m if (distance_m is None or not math.isfinite(distance_m) or distance_m < 0) else distance_m
        roll, pitch, yaw = e.euler_rad
        h = d * math.cos(roll) * math.cos(pitch) - self.cfg.range_ground_m
        # PX4 convention: +vx gives +Y flow, +vy gives -X flow; the sensor's own rotation adds the gyro rate
        vbx = (fy - gy) * d
        vby = -(fx - gx) * d
        e.flow_vel_body_m_s = np.array([vbx, vby])
        if h < self.cfg.flow_min_height_m:
            vbx = vby = 0.0  # on the ground: at rest
        # the flow measures the body-frame velocity (x, y) over the distance along the sensor axis; with the
        # vertical velocity known from the height filter, solve R^T v = v_body for the horizontal NED
        # components (a tilted sensor sees part of the climb rate as lateral motion)
        r = quat_to_rot_frd_to_ned(e.q)
        vd = float(e.vel_ned_m_s[2]) if h >= self.cfg.flow_min_height_m else 0.0
        a00, a01, a10, a11 = r[0, 0], r[1, 0], r[0, 1], r[1, 1]
        b0 = vbx - r[2, 0] * vd
        b1 = vby - r[2, 1] * vd
        det = a00 * a11 - a01 * a10
        if abs(det) > 0.25:
            vn = (b0 * a11 - a01 * b1) / det
            ve = (a00 * b1 - a10 * b0) / det
        else:  # beyond ~60 deg of tilt: heading rotation only
            cy, sy = math.cos(yaw), math.sin(yaw)
            vn = cy * vbx - sy * vby
            ve = sy * vbx + cy * vby
        k = min(1.0, self.cfg.vxy_k_per_s * dt)
        ki = self.cfg.k_acc_bias_per_s2 * dt
        innov_n, innov_e = vn - e.vel_ned_m_s[0], ve - e.vel_ned_m_s[1]
        e.vel_ned_m_s[0] += k * innov_n
        e.vel_ned_m_s[1] += k * innov_e
        if not self.on_ground and h >= self.cfg.flow_min_height_m:
            # rotate the estimate so that its specific force explains the velocity error: a rotation
            # (dx, dy) about N, E changes the NED specific force by (-g dy, g dx)
            kt = self.cfg.k_tilt_per_s / G0_M_S2
            self._tilt_corr_ned[0] = kt * innov_e
            self._tilt_corr_ned[1] = -kt * innov_n
        if not self.on_ground and h >= self.cfg.flow_min_height_m:
            # integral action: the accelerometer bias (and attitude error) would otherwise leave a steady
            # velocity error of bias / k, i.e. a slow drift of the vehicle while the estimate holds still
            self._acc_bias_ned[0] = min(0.5, max(-0.5, self._acc_bias_ned[0] - ki * innov_n))
            self._acc_bias_ned[1] = min(0.5, max(-0.5, self._acc_bias_ned[1] - ki * innov_e))

    def set_ground_truth(self, t_s: float, q: np.ndarray, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray,
                         rates_frd_rad_s: np.ndarray) -> None:
        """Debugging option: overwrite the estimate with the simulator's ground truth."""
        e = self.est
        e.t_s = t_s
        e.q = np.asarray(q, float) / np.linalg.norm(q)
        e.euler_rad = _euler(e.q)
        e.pos_ned_m = np.asarray(pos_ned_m, float).copy()
        e.vel_ned_m_s = np.asarray(vel_ned_m_s, float).copy()
        e.rates_frd_rad_s = np.asarray(rates_frd_rad_s, float).copy()
        e.attitude_valid = True
        e.ground_truth = True

    # ------------------------------------------------------------------ internals
    def _init_attitude(self, acc: np.ndarray) -> None:
        e = self.est
        roll = math.atan2(-acc[1], -acc[2])
        pitch = math.atan2(acc[0], math.hypot(acc[1], acc[2]))
        e.q = euler_to_quat(roll, pitch, 0.0)
        yaw = self._mag_yaw(quat_to_rot_frd_to_ned(e.q)) or 0.0
        e.q = euler_to_quat(roll, pitch, yaw)
        e.euler_rad = _euler(e.q)
        e.attitude_valid = True

    def _mag_yaw(self, rot: np.ndarray) -> float | None:
        m = self._mag_frd
        if m is None or not np.all(np.isfinite(m)) or np.linalg.norm(m) < 1e-6:
            return None
        # rotate the body field by roll and pitch only (heading frame)
        roll, pitch, _ = _euler(self.est.q)
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        mx = cp * m[0] + sp * sr * m[1] + sp * cr * m[2]
        my = cr * m[1] - sr * m[2]
        return _wrap(math.atan2(-my, mx) + self.cfg.mag_decl_rad)

    def _update_health(self, t_s: float) -> None:
        e = self.est
        e.range_healthy = (not self.range_fault_injected) and (t_s - self._t_range) < self.cfg.range_timeout_s \
            and self._range_in_limits
        e.flow_healthy = (not self.flow_fault_injected) and (t_s - self._t_flow) < self.cfg.flow_timeout_s \
            and e.range_healthy
        e.xy_valid = (not self.flow_fault_injected) and e.range_healthy and \
            ((t_s - self._t_flow) < self.cfg.noaid_timeout_s)

    def _correct_height(self, t_s: float) -> None:
        e = self.est
        if e.range_healthy:
            roll, pitch, _ = e.euler_rad
            z_meas = -(self._range_m * math.cos(roll) * math.cos(pitch) - self.cfg.range_ground_m)
            if self._baro_alt_m is not None:
                # keep the barometer's reference aligned so a switch to baro height is seamless
                self._baro_ref_m = self._baro_alt_m + z_meas
        elif self._baro_alt_m is not None and self._baro_ref_m is not None:
            z_meas = -(self._baro_alt_m - self._baro_ref_m)
        else:
            return
        if self._t_z_corr is None:
            self._t_z_corr = t_s
            e.pos_ned_m[2] = z_meas
            return
        dt = t_s - self._t_z_corr
        self._t_z_corr = t_s
        w, z = self.cfg.z_omega_rad_s, self.cfg.z_zeta
        err = z_meas - e.pos_ned_m[2]
        e.pos_ned_m[2] += min(1.0, 2 * z * w * dt) * err
        e.vel_ned_m_s[2] += w * w * dt * err


_ZERO3 = np.zeros(3)


@njit(cache=True)
def _imu_kernel(q, gyro, acc, mag, have_mag, k_acc, k_mag, decl, dt, acc_bias, vel, pos, out, gbias, k_bias,
                tilt_ned):
    """Mahony attitude update (in place on q; gyro bias ``gbias`` learnt with ``k_bias``), NED specific
    force + g, velocity/position propagation. out = [roll, pitch, yaw, a_n, a_e, a_d]."""
    w0, w1, w2 = gyro[0] - gbias[0], gyro[1] - gbias[1], gyro[2] - gbias[2]
    e0 = e1 = e2 = 0.0
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    # predicted down in body = third row of R (FRD -> NED)
    d0 = 2 * (qx * qz - qw * qy)
    d1 = 2 * (qy * qz + qw * qx)
    d2 = 1 - 2 * (qx * qx + qy * qy)
    an = math.sqrt(acc[0] ** 2 + acc[1] ** 2 + acc[2] ** 2)
    if 0.5 * G0_M_S2 < an < 1.5 * G0_M_S2:
        a0, a1, a2 = -acc[0] / an, -acc[1] / an, -acc[2] / an
        e0 = a1 * d2 - a2 * d1
        e1 = a2 * d0 - a0 * d2
        e2 = a0 * d1 - a1 * d0
        w0 += k_acc * e0
        w1 += k_acc * e1
        w2 += k_acc * e2
    if have_mag:
        roll = math.atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
        sp_ = 2 * (qw * qy - qz * qx)
        pitch = math.asin(max(-1.0, min(1.0, sp_)))
        yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        cr, sr, cp, spp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        mx = cp * mag[0] + spp * sr * mag[1] + spp * cr * mag[2]
        my = cr * mag[1] - sr * mag[2]
        if mx * mx + my * my > 1e-12:
            yaw_m = math.atan2(-my, mx) + decl
            err = (yaw_m - yaw + math.pi) % (2 * math.pi) - math.pi
            w0 += k_mag * err * d0
            w1 += k_mag * err * d1
            w2 += k_mag * err * d2
            e0 += err * d0
            e1 += err * d1
            e2 += err * d2
    # world-frame tilt correction (from the flow velocity) in body axes: R^T tilt_ned
    if tilt_ned[0] != 0.0 or tilt_ned[1] != 0.0:
        # R^T v for v = (tilt_n, tilt_e, 0): columns 0 and 1 of R
        b0 = (1 - 2 * (qy * qy + qz * qz)) * tilt_ned[0] + 2 * (qx * qy + qw * qz) * tilt_ned[1]
        b1 = 2 * (qx * qy - qw * qz) * tilt_ned[0] + (1 - 2 * (qx * qx + qz * qz)) * tilt_ned[1]
        b2 = 2 * (qx * qz + qw * qy) * tilt_ned[0] + 2 * (qy * qz - qw * qx) * tilt_ned[1]
        w0 += b0
        w1 += b1
        w2 += b2
        e0 += b0
        e1 += b1
        e2 += b2
    if k_bias > 0.0:
        gbias[0] -= k_bias * e0 * dt
        gbias[1] -= k_bias * e1 * dt
        gbias[2] -= k_bias * e2 * dt
    # q += 0.5 q x [0, w] dt
    nw = qw + 0.5 * dt * (-qx * w0 - qy * w1 - qz * w2)
    nx = qx + 0.5 * dt * (qw * w0 + qy * w2 - qz * w1)
    ny = qy + 0.5 * dt * (qw * w1 - qx * w2 + qz * w0)
    nz = qz + 0.5 * dt * (qw * w2 + qx * w1 - qy * w0)
    n = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    qw, qx, qy, qz = nw / n, nx / n, ny / n, nz / n
    q[0], q[1], q[2], q[3] = qw, qx, qy, qz
    out[0] = math.atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
    out[1] = math.asin(max(-1.0, min(1.0, 2 * (qw * qy - qz * qx))))
    out[2] = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    r00 = 1 - 2 * (qy * qy + qz * qz)
    r01 = 2 * (qx * qy - qw * qz)
    r02 = 2 * (qx * qz + qw * qy)
    r10 = 2 * (qx * qy + qw * qz)
    r11 = 1 - 2 * (qx * qx + qz * qz)
    r12 = 2 * (qy * qz - qw * qx)
    r20 = 2 * (qx * qz - qw * qy)
    r21 = 2 * (qy * qz + qw * qx)
    r22 = 1 - 2 * (qx * qx + qy * qy)
    out[3] = r00 * acc[0] + r01 * acc[1] + r02 * acc[2] - acc_bias[0]
    out[4] = r10 * acc[0] + r11 * acc[1] + r12 * acc[2] - acc_bias[1]
    out[5] = r20 * acc[0] + r21 * acc[1] + r22 * acc[2] + G0_M_S2
    for i in range(3):
        vel[i] += out[3 + i] * dt
        pos[i] += vel[i] * dt


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
