"""The estimator and arming configuration for indoor flight on optical flow and a downward range finder
(a Pixhawk with a PX4Flow and a Lidar-Lite, no GPS), per supported PX4 version. Pure data, no I/O.

Each value carries its reason; ``tricopter-gcs generate`` writes them into the ``.params`` and NSH files
beside the allocation and the gains. What was measured on the real PX4 v1.16.0 SITL build
(``docs/px4-facts.md`` F, and this project's CI flight in
``tests/loop/test_px4_sitl_flight.py``) is marked as such; the v1.14 / v1.15 choices follow PX4's source history
and were not flown here (no such build on these machines).

Height reference, the one choice that differs by version:

- v1.14: ``EKF2_HGT_REF 2`` (range finder), PX4's documented indoor flow set-up. EKF2 had a separate
  terrain estimator then.
- v1.15 and v1.16: EKF2 estimates terrain as a filter state (PX4 PR #23263, 2024-06). With
  ``EKF2_HGT_REF 2`` and no GPS its start condition for optical flow (terrain valid, or horizontal aiding)
  is never met, so flow fusion never starts and the local position is lost seconds after take-off (PX4
  issues #25248 / #26911, fixed by PR #26960 after v1.16.0; measured on v1.16.0: "Failsafe: blind land").
  So the barometer is the reference, with the range finder fused as a conditional height aid
  (``EKF2_RNG_CTRL 1``). Two defaults then defeat a low hover (measured on v1.16.0, section I): below
  ``EKF2_GND_MAX_HGT`` (0.5 m) EKF2's ground-effect dead zone (``EKF2_GND_EFF_DZ`` 4 m) zeroes every negative
  baro innovation, and the baro's default weight (``EKF2_BARO_NOISE`` 3.5 m) is too low to tie the height:
  the estimate held 0.45 m while the true height sank to 0.25 m. ``EKF2_GND_EFF_DZ 0`` and
  ``EKF2_BARO_NOISE 0.2`` hold the true height (0.4497 m mean in section I). On hardware the baro sees rotor
  wash that SITL does not: check the baro innovations in the first flight's log (``tricopter-gcs report``).

Arming without GPS: ``SYS_HAS_GPS 0`` and ``COM_ARM_WO_GPS 1`` remove the GPS checks, but PX4 boots in Hold
(AUTO_LOITER), which needs a global position for a multicopter (``ModeUtil/mode_requirements.cpp``): with no
GPS that exists only once EKF2 has an origin. No parameter sets one; the ground station sends
SET_GPS_GLOBAL_ORIGIN once per boot (``tricopter-gcs origin``, done by ``sitl up --autopilot px4`` and by
``hover-test``; QGroundControl: "Set EKF origin"). Logging: ``SDLOG_MODE 0`` logs from arming to disarming
(PX4 SITL's own default, 1, logs from boot: hundreds of MB per hour at 10x real time).
"""
from __future__ import annotations

from dataclasses import dataclass

from tricopter_gcs.px4.metadata import normalise_version

__all__ = ["IndoorSetting", "indoor_flow_settings", "indoor_flow_params", "PX4FLOW_MIN_DISTANCE_M",
           "PX4_POS_FS_DELAY_S"]

#: a PX4Flow's minimum distance (its lens focus): below it the flow quality is 0 and PX4 fuses no flow in the air
PX4FLOW_MIN_DISTANCE_M = 0.3
#: PX4 v1.16's COM_POS_FS_DELAY default: the position-loss failsafe acts this long after the estimate is lost
PX4_POS_FS_DELAY_S = 1.0


@dataclass(frozen=True)
class IndoorSetting:
    name: str
    value: int | float
    reason: str


_COMMON = (
    IndoorSetting("SYS_HAS_GPS", 0, "no GPS indoors: no GPS pre-flight checks"),
    IndoorSetting("COM_ARM_WO_GPS", 1, "allow arming without GPS (the origin comes from the ground station)"),
    IndoorSetting("EKF2_GPS_CTRL", 0, "do not fuse GPS"),
    IndoorSetting("EKF2_OF_CTRL", 1, "fuse optical flow (PX4Flow) for horizontal velocity"),
    IndoorSetting("EKF2_RNG_CTRL", 1, "fuse the range finder (Lidar-Lite) as a height aid when conditions allow"),
    IndoorSetting("SDLOG_MODE", 0, "log from arming to disarming"),
    IndoorSetting("MIS_TAKEOFF_ALT", 0.45, "take off to the paper's hover height (Section 5); PX4's 2.5 m is "
                                           "too high under a ceiling"),
    IndoorSetting("NAV_MC_ALT_RAD", 0.05, "the take-off ends within 5 cm of MIS_TAKEOFF_ALT: with PX4's 0.8 m "
                                          "it ended at once and Hold climbed on slowly (true 0.27 m at the switch)"),
)

_BARO_REF = (
    IndoorSetting("EKF2_HGT_REF", 0, "barometer as height reference: with range as reference v1.15-v1.16.0 "
                                     "never start flow fusion without GPS (PX4 #25248, fixed by #26960)"),
    IndoorSetting("EKF2_GND_EFF_DZ", 0.0, "no ground-effect dead zone: it zeroes negative baro innovations below "
                                         "EKF2_GND_MAX_HGT, and the estimate walks away from the true height"),
    IndoorSetting("EKF2_BARO_NOISE", 0.2, "weight the barometer enough to tie absolute height in a low hover "
                                          "(default 3.5 m)"),
)

_RANGE_REF = (
    IndoorSetting("EKF2_HGT_REF", 2, "range finder as height reference (PX4's indoor flow set-up before the "
                                     "terrain state of v1.15)"),
)


def indoor_flow_settings(version: str) -> tuple[IndoorSetting, ...]:
    """The settings for PX4 ``version`` (1.14, 1.15, 1.16), in the order they are written."""
    ver = normalise_version(version)
    return _COMMON + (_RANGE_REF if ver == "1.14" else _BARO_REF)


def indoor_flow_params(version: str) -> dict[str, int | float]:
    return {s.name: s.value for s in indoor_flow_settings(version)}
