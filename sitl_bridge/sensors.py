"""Sensor models for the bridge: what PX4 needs to fly the tricopter indoors on optical flow.

Pure: no I/O; all randomness comes from one seeded ``numpy.random.Generator`` (same seed, same readings).
Each sensor has its own schedule in simulation time (``*_rate_hz``); :meth:`SensorSuite.sample` is called
once per IMU step and returns a :class:`SensorFrame` holding whatever is due at that time.

- IMU (every call, PX4 expects 250 Hz): specific force in FRD (``-g`` on z at rest) and body rates, white
  noise plus a constant turn-on bias per axis drawn from the seed. The specific force is what the plant
  reports for the step (its mean over the step: rotor, drag and the feet's contact forces over the mass, so
  a touchdown's impulse appears in it); on the ground as in the air, nothing overrides it.
- Magnetometer (100 Hz): the Earth field from total intensity, inclination and declination, in gauss, in FRD.
- Barometer (50 Hz): ISA pressure (hPa) and temperature (degC) from the altitude, noise on the altitude.
- Optical flow (50 Hz), like a PX4Flow: integrated flow about x and y over the integration time, integrated
  gyro, quality. PX4's convention (``sensor_optical_flow.pixel_flow``: a RH rotation about the body axis
  gives a positive value; EKF2 negates it on the way in, see ``VehicleOpticalFlow.cpp`` / ``EKF2.cpp``):
  ``flow_x = integral(p - v_y / d) dt``, ``flow_y = integral(q + v_x / d) dt`` with body velocity v and
  distance d along the sensor axis, so forward motion gives +Y flow and motion to the right -X flow, as
  PX4's optical-flow docs state. A pure rotation gives flow equal to the integrated gyro.
- Range finder (50 Hz), downward, like a Lidar-Lite: distance along the body z axis to a flat floor,
  noise, valid only within [min, max] and at moderate tilt.
- GPS (off by default, 10 Hz when on): position from a flat-earth projection about the home point.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from tricopter_gcs.px4.indoor import PX4FLOW_MIN_DISTANCE_M

__all__ = [
    "SensorConfig",
    "EarthField",
    "ImuSample",
    "MagSample",
    "BaroSample",
    "FlowSample",
    "RangeSample",
    "GpsSample",
    "SensorFrame",
    "SensorSuite",
    "isa_pressure_pa",
    "isa_temperature_k",
    "earth_field_ned_gauss",
    "ned_to_geodetic",
]

#: ISA sea-level pressure (Pa), temperature (K), lapse rate (K/m), exponent g M / (R L)
ISA_P0_PA = 101325.0
ISA_T0_K = 288.15
ISA_LAPSE_K_M = 0.0065
ISA_EXP = 5.25588
EARTH_RADIUS_M = 6371000.0  # PX4 CONSTANTS_RADIUS_OF_EARTH (map projection)


@dataclass(frozen=True)
class EarthField:
    """Earth magnetic field at the flying site. Default: approximate values for Manchester, UK (the
    paper's lab), ~2025; not a WMM evaluation. PX4 takes the declination from its world magnetic model at the
    EKF origin, so `sitl up` sets the origin there (``tricopter_gcs.link.commands.DEFAULT_ORIGIN``)."""

    intensity_gauss: float = 0.49
    inclination_deg: float = 67.0
    declination_deg: float = -1.0


@dataclass(frozen=True)
class SensorConfig:
    """Rates, noise and limits. Standard deviations are per sample; units in names."""

    imu_rate_hz: float = 250.0
    mag_rate_hz: float = 100.0
    baro_rate_hz: float = 50.0
    flow_rate_hz: float = 50.0
    range_rate_hz: float = 50.0
    gps_rate_hz: float = 10.0
    gps_enabled: bool = False

    accel_noise_m_s2: float = 0.05
    accel_bias_m_s2: float = 0.02
    gyro_noise_rad_s: float = 0.003
    gyro_bias_rad_s: float = 0.001
    mag_noise_gauss: float = 0.002
    baro_alt_noise_m: float = 0.05
    baro_temp_noise_c: float = 0.02
    flow_noise_rad_s: float = 0.01
    range_noise_m: float = 0.01
    gps_pos_noise_m: float = 0.3
    gps_vel_noise_m_s: float = 0.05

    earth: EarthField = field(default_factory=EarthField)
    home_lat_deg: float = 53.4668
    home_lon_deg: float = -2.2339
    home_alt_msl_m: float = 50.0

    #: PX4Flow-like flow sensor: usable distance range (m); quality 0 outside it
    flow_min_distance_m: float = PX4FLOW_MIN_DISTANCE_M
    flow_max_distance_m: float = 5.0
    #: Lidar-Lite-like range finder (PX4's ll40ls driver uses 0.05..25 m)
    range_min_m: float = 0.05
    range_max_m: float = 25.0
    #: sensor height above the floor when the vehicle stands on the ground (added to the CG height)
    range_offset_m: float = 0.10
    #: readings are invalid beyond this tilt of the body z axis
    range_max_tilt_deg: float = 60.0
    #: HIL_OPTICAL_FLOW.distance: -1 (unknown) lets PX4 use the downward DISTANCE_SENSOR
    flow_reports_distance: bool = False

    def validate(self) -> "SensorConfig":
        for name in ("imu_rate_hz", "mag_rate_hz", "baro_rate_hz", "flow_rate_hz", "range_rate_hz", "gps_rate_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 < v <= 2000.0):
                raise ValueError(f"{name} must be in (0, 2000] Hz, got {v!r}")
        if not self.range_min_m < self.range_max_m:
            raise ValueError(f"range_min_m ({self.range_min_m}) must be < range_max_m ({self.range_max_m})")
        for name in ("accel_noise_m_s2", "gyro_noise_rad_s", "mag_noise_gauss", "baro_alt_noise_m", "flow_noise_rad_s",
                     "range_noise_m", "accel_bias_m_s2", "gyro_bias_rad_s"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        return self


# ---------------------------------------------------------------------------------------------- samples
@dataclass(frozen=True)
class ImuSample:
    accel_frd_m_s2: tuple[float, float, float]
    gyro_frd_rad_s: tuple[float, float, float]


@dataclass(frozen=True)
class MagSample:
    field_frd_gauss: tuple[float, float, float]


@dataclass(frozen=True)
class BaroSample:
    pressure_hpa: float
    temperature_c: float
    pressure_alt_m: float


@dataclass(frozen=True)
class FlowSample:
    integration_time_us: int
    integrated_x_rad: float
    integrated_y_rad: float
    integrated_gyro_rad: tuple[float, float, float]
    quality: int
    distance_m: float  # -1 = unknown


@dataclass(frozen=True)
class RangeSample:
    distance_m: float
    valid: bool
    min_m: float
    max_m: float
    noise_m: float


@dataclass(frozen=True)
class GpsSample:
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    vel_ned_m_s: tuple[float, float, float]
    eph_m: float
    epv_m: float
    fix_type: int
    satellites: int


@dataclass(frozen=True)
class SensorFrame:
    """What is due at one IMU time. ``mag``/``baro`` are None when not updated at this time (HIL_SENSOR
    then clears their fields_updated bits); ``last_mag``/``last_baro`` keep the previous values."""

    time_us: int
    imu: ImuSample
    mag: MagSample | None
    baro: BaroSample | None
    last_mag: MagSample
    last_baro: BaroSample
    flow: FlowSample | None = None
    range: RangeSample | None = None
    gps: GpsSample | None = None


# ---------------------------------------------------------------------------------------------- physics
def isa_temperature_k(alt_msl_m: float) -> float:
    return ISA_T0_K - ISA_LAPSE_K_M * alt_msl_m


def isa_pressure_pa(alt_msl_m: float) -> float:
    """ISA troposphere: p = p0 (1 - L h / T0)^(g M / (R L))."""
    return ISA_P0_PA * (1.0 - ISA_LAPSE_K_M * alt_msl_m / ISA_T0_K) ** ISA_EXP


def earth_field_ned_gauss(e: EarthField) -> np.ndarray:
    inc = math.radians(e.inclination_deg)
    dec = math.radians(e.declination_deg)
    h = e.intensity_gauss * math.cos(inc)
    return np.array([h * math.cos(dec), h * math.sin(dec), e.intensity_gauss * math.sin(inc)])


def ned_to_geodetic(n_m: float, e_m: float, d_m: float, lat0_deg: float, lon0_deg: float, alt0_m: float):
    """Flat-earth (small-offset) NED -> (lat deg, lon deg, alt MSL m) about a home point."""
    lat = lat0_deg + math.degrees(n_m / EARTH_RADIUS_M)
    lon = lon0_deg + math.degrees(e_m / (EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))))
    return lat, lon, alt0_m - d_m


class _Schedule:
    __slots__ = ("period_us", "next_us")

    def __init__(self, rate_hz: float) -> None:
        self.period_us = 1e6 / rate_hz
        self.next_us = 0.0

    def due(self, t_us: int) -> bool:
        if t_us + 1e-6 >= self.next_us:
            # keep the average rate: advance by whole periods, never fall behind more than one
            self.next_us += self.period_us
            if self.next_us <= t_us:
                self.next_us = t_us + self.period_us
            return True
        return False


class SensorSuite:
    """All sensors of the vehicle, sampled from the plant's ground truth.

    Parameters
    ----------
    config : SensorConfig
    seed : int
        Seed of the noise and bias generator (same seed, same readings for the same trajectory).
    """

    _BLOCK = 8192

    def __init__(self, config: SensorConfig | None = None, seed: int = 0) -> None:
        self.config = (config or SensorConfig()).validate()
        self.seed = int(seed)
        self.noise_scale = 1.0
        self.flow_dropout = False
        self.range_dropout = False
        self._b_ned = earth_field_ned_gauss(self.config.earth)
        self._cos_range_tilt = math.cos(math.radians(self.config.range_max_tilt_deg))
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Restart the schedules, the flow integrator and the noise stream (from ``seed`` or the
        suite's seed); draw new turn-on biases."""
        if seed is not None:
            self.seed = int(seed)
        c = self.config
        self._rng = np.random.default_rng(self.seed)
        self.accel_bias = self._rng.normal(0.0, c.accel_bias_m_s2, 3) if c.accel_bias_m_s2 > 0 else np.zeros(3)
        self.gyro_bias = self._rng.normal(0.0, c.gyro_bias_rad_s, 3) if c.gyro_bias_rad_s > 0 else np.zeros(3)
        self._buf = self._rng.standard_normal(self._BLOCK)
        self._k = 0
        self._mag = _Schedule(c.mag_rate_hz)
        self._baro = _Schedule(c.baro_rate_hz)
        self._flow = _Schedule(c.flow_rate_hz)
        self._range = _Schedule(c.range_rate_hz)
        self._gps = _Schedule(c.gps_rate_hz)
        self._flow_acc = [0.0, 0.0, 0.0, 0.0, 0.0]  # flow x, flow y, gyro x, y, z (rad)
        self._flow_t_us = 0
        self._flow_started = False
        self._flow_quality_sum = 0.0
        self._flow_n = 0
        self._last_t_us: int | None = None
        self._last_mag = MagSample((0.0, 0.0, 0.0))
        self._last_baro = BaroSample(isa_pressure_pa(c.home_alt_msl_m) / 100.0,
                                     isa_temperature_k(c.home_alt_msl_m) - 273.15, c.home_alt_msl_m)

    # -------------------------------------------------------------------- noise
    def _n(self) -> float:
        if self._k >= self._BLOCK:
            self._buf = self._rng.standard_normal(self._BLOCK)
            self._k = 0
        v = self._buf[self._k]
        self._k += 1
        return float(v)

    # -------------------------------------------------------------------- sample
    def sample(self, time_us: int, x: np.ndarray, rot_frd_to_ned: np.ndarray, specific_force_frd: np.ndarray,
               landed: bool = False) -> SensorFrame:
        """Sensor readings at ``time_us`` for the 13-state ``x`` (pos NED, vel NED, q, rates FRD), its
        rotation matrix and the specific force (FRD, m/s^2)."""
        c = self.config
        s = self.noise_scale
        n = self._n
        dt = 0.0 if self._last_t_us is None else (time_us - self._last_t_us) * 1e-6
        self._last_t_us = time_us
        r = rot_frd_to_ned
        p, q, rr = float(x[10]), float(x[11]), float(x[12])
        an = c.accel_noise_m_s2 * s
        gn = c.gyro_noise_rad_s * s
        ab, gb = self.accel_bias, self.gyro_bias
        imu = ImuSample(
            (float(specific_force_frd[0]) + ab[0] + an * n(), float(specific_force_frd[1]) + ab[1] + an * n(),
             float(specific_force_frd[2]) + ab[2] + an * n()),
            (p + gb[0] + gn * n(), q + gb[1] + gn * n(), rr + gb[2] + gn * n()),
        )
        height_m = -float(x[2])
        mag = baro = flow = rng = gps = None
        if self._mag.due(time_us):
            b = self._b_ned
            mn = c.mag_noise_gauss * s
            mag = MagSample(tuple(float(r[0, i] * b[0] + r[1, i] * b[1] + r[2, i] * b[2]) + mn * n() for i in range(3)))
            self._last_mag = mag
        if self._baro.due(time_us):
            alt = c.home_alt_msl_m + height_m + c.baro_alt_noise_m * s * n()
            baro = BaroSample(isa_pressure_pa(alt) / 100.0, isa_temperature_k(alt) - 273.15 + c.baro_temp_noise_c * s * n(), alt)
            self._last_baro = baro

        # distance from the sensor to the floor along the body z axis (flat floor)
        cos_tilt = float(r[2, 2])
        vx, vy, vz = float(x[3]), float(x[4]), float(x[5])
        h_sensor = height_m + c.range_offset_m
        d_axis = h_sensor / cos_tilt if cos_tilt > 1e-3 else math.inf

        # optical flow: integrate every IMU step, emit at the flow rate
        if dt > 0.0:
            # body velocity: R^T v_ned
            vbx = float(r[0, 0]) * vx + float(r[1, 0]) * vy + float(r[2, 0]) * vz
            vby = float(r[0, 1]) * vx + float(r[1, 1]) * vy + float(r[2, 1]) * vz
            fa = self._flow_acc
            if math.isfinite(d_axis) and d_axis > 1e-3:
                fx = p - vby / d_axis
                fy = q + vbx / d_axis
            else:
                fx, fy = p, q
            fn = c.flow_noise_rad_s * s
            fa[0] += (fx + fn * n()) * dt
            fa[1] += (fy + fn * n()) * dt
            fa[2] += (p + gb[0]) * dt
            fa[3] += (q + gb[1]) * dt
            fa[4] += (rr + gb[2]) * dt
            good = (c.flow_min_distance_m <= d_axis <= c.flow_max_distance_m) and not landed
            self._flow_quality_sum += 255.0 if good else 0.0
            self._flow_n += 1
        if self._flow.due(time_us):
            if self._flow_started and self._flow_n > 0:
                qual = int(round(self._flow_quality_sum / self._flow_n))
                fa = self._flow_acc
                flow = FlowSample(
                    integration_time_us=int(time_us - self._flow_t_us),
                    integrated_x_rad=fa[0],
                    integrated_y_rad=fa[1],
                    integrated_gyro_rad=(fa[2], fa[3], fa[4]),
                    quality=qual,
                    distance_m=(d_axis if c.flow_reports_distance and math.isfinite(d_axis) else -1.0),
                )
            self._flow_acc = [0.0, 0.0, 0.0, 0.0, 0.0]
            self._flow_quality_sum = 0.0
            self._flow_n = 0
            self._flow_t_us = time_us
            self._flow_started = True
            if self.flow_dropout:
                flow = None

        if self._range.due(time_us):
            tilt_ok = cos_tilt >= self._cos_range_tilt
            meas = d_axis + c.range_noise_m * s * n() if math.isfinite(d_axis) else c.range_max_m + 1.0
            valid = tilt_ok and (c.range_min_m <= meas <= c.range_max_m)
            rng = RangeSample(meas, valid, c.range_min_m, c.range_max_m, c.range_noise_m * s)
            if self.range_dropout:
                rng = None

        if c.gps_enabled and self._gps.due(time_us):
            pn = c.gps_pos_noise_m * s
            vn = c.gps_vel_noise_m_s * s
            lat, lon, alt = ned_to_geodetic(float(x[0]) + pn * n(), float(x[1]) + pn * n(), float(x[2]) + pn * n(),
                                            c.home_lat_deg, c.home_lon_deg, c.home_alt_msl_m)
            gps = GpsSample(lat, lon, alt, (float(x[3]) + vn * n(), float(x[4]) + vn * n(), float(x[5]) + vn * n()),
                            max(pn, 0.01), max(pn * 1.5, 0.01), 3, 12)

        return SensorFrame(time_us, imu, mag, baro, self._last_mag, self._last_baro, flow, rng, gps)


def with_rates(config: SensorConfig, **rates_hz: float) -> SensorConfig:
    """A copy of ``config`` with other rates (e.g. ``with_rates(c, flow_rate_hz=70)``)."""
    return replace(config, **rates_hz)
