"""A realistic PX4 v1.16 parameter set (about 1,000 names with PX4's types and typical defaults).

It stands in for the firmware's parameter table in the PX4-semantics parameter server. Names and types follow
PX4's naming (multicopter controllers, EKF2, control allocation, output functions, calibration, RC, MAVLink,
battery, commander, logger, ...). Where the project's PX4 metadata table
(:func:`tricopter_gcs.px4.metadata.param_table`) knows a parameter, its type and default win; the
table is imported lazily so that this module works without it.
"""
from __future__ import annotations

import functools

from tricopter_gcs.px4.params import PX4Param, ParamSet, ParamType

__all__ = ["default_px4_params", "ROTOR_GROUP_RE", "TILT_GROUP_RE"]

I, F = ParamType.INT32, ParamType.REAL32

ROTOR_GROUP_RE = r"^CA_ROTOR(\d+)_"
TILT_GROUP_RE = r"^CA_SV_TL(\d+)_"

# explicit (name, type, default) of commonly used parameters
_EXPLICIT: list[tuple[str, ParamType, float | int]] = [
    ("SYS_AUTOSTART", I, 10016), ("SYS_AUTOCONFIG", I, 0), ("SYS_HITL", I, 0), ("SYS_HAS_GPS", I, 1),
    ("SYS_HAS_MAG", I, 1), ("SYS_HAS_BARO", I, 1), ("SYS_HAS_NUM_DIST", I, 0), ("SYS_HAS_NUM_OF", I, 0),
    ("SYS_BL_UPDATE", I, 0), ("SYS_CAL_ACCEL", I, 0), ("SYS_CAL_BARO", I, 0), ("SYS_CAL_GYRO", I, 0),
    ("SYS_CAL_TDEL", I, 24), ("SYS_CAL_TMAX", I, 10), ("SYS_CAL_TMIN", I, 5), ("SYS_FAC_CAL_MODE", I, 0),
    ("SYS_RGB_MAXBRT", F, 1.0), ("SYS_STCK_EN", I, 1), ("SYS_DM_BACKEND", I, 0), ("SYS_FAILURE_EN", I, 0),
    ("SYS_VEHICLE_RESP", F, -0.4), ("SYS_BOOT_CNT", I, 0),
    ("MAV_TYPE", I, 2), ("MAV_SYS_ID", I, 1), ("MAV_COMP_ID", I, 1), ("MAV_PROTO_VER", I, 0),
    ("MAV_RADIO_ID", I, 0), ("MAV_USEHILGPS", I, 0), ("MAV_FWDEXTSP", I, 1), ("MAV_HASH_CHK_EN", I, 1),
    ("MAV_HB_FORW_EN", I, 1), ("MAV_SIK_RADIO_ID", I, 0), ("MAV_S_FORWARD", I, 0),
    ("MC_ROLLRATE_P", F, 0.15), ("MC_ROLLRATE_I", F, 0.2), ("MC_ROLLRATE_D", F, 0.003),
    ("MC_ROLLRATE_FF", F, 0.0), ("MC_ROLLRATE_K", F, 1.0), ("MC_RR_INT_LIM", F, 0.3),
    ("MC_PITCHRATE_P", F, 0.15), ("MC_PITCHRATE_I", F, 0.2), ("MC_PITCHRATE_D", F, 0.003),
    ("MC_PITCHRATE_FF", F, 0.0), ("MC_PITCHRATE_K", F, 1.0), ("MC_PR_INT_LIM", F, 0.3),
    ("MC_YAWRATE_P", F, 0.2), ("MC_YAWRATE_I", F, 0.1), ("MC_YAWRATE_D", F, 0.0), ("MC_YAWRATE_FF", F, 0.0),
    ("MC_YAWRATE_K", F, 1.0), ("MC_YR_INT_LIM", F, 0.3), ("MC_BAT_SCALE_EN", I, 0), ("MC_YAW_TQ_CUTOFF", F, 2.0),
    ("MC_ROLL_P", F, 6.5), ("MC_PITCH_P", F, 6.5), ("MC_YAW_P", F, 2.8), ("MC_YAW_WEIGHT", F, 0.4),
    ("MC_ROLLRATE_MAX", F, 220.0), ("MC_PITCHRATE_MAX", F, 220.0), ("MC_YAWRATE_MAX", F, 200.0),
    ("MC_MAN_TILT_TAU", F, 0.0), ("MC_AIRMODE", I, 0), ("MC_ACRO_R_MAX", F, 720.0),
    ("MC_ACRO_P_MAX", F, 720.0), ("MC_ACRO_Y_MAX", F, 540.0), ("MC_ACRO_EXPO", F, 0.69),
    ("MC_ACRO_EXPO_Y", F, 0.69), ("MC_ACRO_SUPEXPO", F, 0.7), ("MC_ACRO_SUPEXPOY", F, 0.7),
    ("MC_ORBIT_RAD_MAX", F, 1000.0), ("MC_ORBIT_YAW_MOD", I, 0),
    ("IMU_GYRO_CUTOFF", F, 40.0), ("IMU_GYRO_RATEMAX", I, 400), ("IMU_DGYRO_CUTOFF", F, 30.0),
    ("IMU_ACCEL_CUTOFF", F, 30.0), ("IMU_INTEG_RATE", I, 200), ("IMU_GYRO_NF0_FRQ", F, 0.0),
    ("IMU_GYRO_NF0_BW", F, 20.0), ("IMU_GYRO_NF1_FRQ", F, 0.0), ("IMU_GYRO_NF1_BW", F, 20.0),
    ("IMU_GYRO_DNF_EN", I, 0), ("IMU_GYRO_DNF_BW", F, 15.0), ("IMU_GYRO_DNF_HMC", I, 3),
    ("IMU_GYRO_DNF_MIN", F, 25.0), ("IMU_GYRO_FFT_EN", I, 0), ("IMU_GYRO_FFT_LEN", I, 512),
    ("IMU_GYRO_FFT_MIN", F, 30.0), ("IMU_GYRO_FFT_MAX", F, 150.0), ("IMU_GYRO_FFT_SNR", F, 10.0),
    ("IMU_GYRO_CAL_EN", I, 1),
    ("CA_AIRFRAME", I, 0), ("CA_METHOD", I, 2), ("CA_ROTOR_COUNT", I, 4), ("CA_SV_TL_COUNT", I, 0),
    ("CA_SV_CS_COUNT", I, 0), ("CA_FAILURE_MODE", I, 0), ("CA_R_REV", I, 0), ("CA_MAX_SVO_THROW", F, 0.0),
    ("CA_SP0_COUNT", I, 3), ("CA_SP0_ANG0", F, 0.0), ("CA_SP0_ANG1", F, 140.0), ("CA_SP0_ANG2", F, 220.0),
    ("CA_SP0_ANG3", F, 0.0), ("CA_SP0_ARM_L0", F, 1.0), ("CA_SP0_ARM_L1", F, 1.0), ("CA_SP0_ARM_L2", F, 1.0),
    ("CA_SP0_ARM_L3", F, 1.0), ("CA_HELI_PITCH_C0", F, -0.05), ("CA_HELI_THR_C0", F, 1.0),
    ("CA_HELI_YAW_CCW", I, 0), ("CA_HELI_YAW_TH_S", F, 0.0), ("CA_HELI_YAW_CP_S", F, 0.0),
    ("CA_HELI_YAW_CP_O", F, 0.0), ("CA_HELI_RPM_SP", F, 1500.0), ("CA_HELI_RPM_P", F, 0.0),
    ("CA_HELI_RPM_I", F, 0.0),
    ("COM_ARM_WO_GPS", I, 1), ("COM_DISARM_LAND", F, 2.0), ("COM_DISARM_PRFLT", F, 10.0),
    ("COM_RC_LOSS_T", F, 0.5), ("COM_DL_LOSS_T", I, 10), ("COM_RCL_EXCEPT", I, 0), ("COM_OF_LOSS_T", F, 1.0),
    ("COM_OBL_RC_ACT", I, 0), ("COM_ARM_IMU_ACC", F, 0.7), ("COM_ARM_IMU_GYR", F, 0.25),
    ("COM_ARM_MAG_ANG", I, 60), ("COM_ARM_MAG_STR", I, 2), ("COM_ARM_EKF_HGT", F, 1.0),
    ("COM_ARM_EKF_POS", F, 0.5), ("COM_ARM_EKF_VEL", F, 0.5), ("COM_ARM_EKF_YAW", F, 0.5),
    ("COM_ARM_CHK_ESCS", I, 0), ("COM_ARM_SDCARD", I, 1), ("COM_ARM_SWISBTN", I, 0), ("COM_ARM_AUTH_REQ", I, 0),
    ("COM_ARMABLE", I, 1), ("COM_CPU_MAX", F, 95.0), ("COM_FLTMODE1", I, -1), ("COM_FLTMODE2", I, -1),
    ("COM_FLTMODE3", I, -1), ("COM_FLTMODE4", I, -1), ("COM_FLTMODE5", I, -1), ("COM_FLTMODE6", I, -1),
    ("COM_FLIGHT_UUID", I, 0), ("COM_HOME_EN", I, 1), ("COM_HOME_IN_AIR", I, 0), ("COM_KILL_DISARM", F, 5.0),
    ("COM_LOW_BAT_ACT", I, 0), ("COM_LKDOWN_TKO", F, 3.0), ("COM_MOT_TEST_EN", I, 1), ("COM_POSCTL_NAVL", I, 0),
    ("COM_POS_FS_DELAY", I, 1), ("COM_PREARM_MODE", I, 0), ("COM_QC_ACT", I, 0), ("COM_RC_ARM_HYST", I, 1000),
    ("COM_RC_IN_MODE", I, 3), ("COM_RC_OVERRIDE", I, 1), ("COM_RC_STICK_OV", F, 30.0), ("COM_SPOOLUP_TIME", F, 1.0),
    ("COM_TAKEOFF_ACT", I, 0), ("COM_VEL_FS_EVH", F, 1.0), ("COM_WIND_MAX", F, -1.0), ("COM_WIND_WARN", F, -1.0),
    ("COM_FAIL_ACT_T", F, 5.0), ("COM_IMB_PROP_ACT", I, 0), ("COM_MODE_ARM_CHK", I, 0), ("COM_THROW_EN", I, 0),
    ("COM_PARACHUTE", I, 0), ("COM_ACT_FAIL_ACT", I, 0), ("COM_ARM_HFLT_CHK", I, 1), ("COM_FLT_TIME_MAX", I, -1),
    ("COM_ACT_FAIL_T", F, 5.0),
    ("NAV_ACC_RAD", F, 10.0), ("NAV_DLL_ACT", I, 0), ("NAV_RCL_ACT", I, 2), ("NAV_FW_ALT_RAD", F, 10.0),
    ("NAV_MC_ALT_RAD", F, 0.8), ("NAV_LOITER_RAD", F, 80.0), ("NAV_TRAFF_AVOID", I, 1), ("NAV_FORCE_VT", I, 1),
    ("NAV_MIN_LTR_ALT", F, -1.0), ("NAV_TRAFF_A_HOR", F, 500.0), ("NAV_TRAFF_A_VER", F, 500.0),
    ("LNDMC_ALT_MAX", F, -1.0), ("LNDMC_ROT_MAX", F, 20.0), ("LNDMC_XY_VEL_MAX", F, 1.5),
    ("LNDMC_Z_VEL_MAX", F, 0.25), ("LNDMC_TRIG_TIME", F, 1.0), ("LNDMC_ALT_GND", F, 2.0),
    ("MIS_TAKEOFF_ALT", F, 2.5), ("MIS_DIST_1WP", F, 900.0), ("MIS_LTRMIN_ALT", F, -1.0),
    ("MIS_YAW_TMT", F, -1.0), ("MIS_YAW_ERR", F, 12.0), ("MIS_MNT_YAW_CTL", I, 0), ("MIS_TKO_LAND_REQ", I, 0),
    ("MIS_COMMAND_TOUT", F, 0.0), ("MIS_PD_TO", F, 5.0),
    ("RTL_RETURN_ALT", F, 60.0), ("RTL_DESCEND_ALT", F, 30.0), ("RTL_LAND_DELAY", F, 0.0),
    ("RTL_MIN_DIST", F, 10.0), ("RTL_TYPE", I, 0), ("RTL_CONE_ANG", I, 45), ("RTL_PLD_MD", I, 0),
    ("RTL_LOITER_RAD", F, 80.0), ("RTL_TIME_FACTOR", F, 1.1), ("RTL_TIME_MARGIN", I, 100), ("RTL_APPR_FORCE", I, 0),
    ("GF_ACTION", I, 2), ("GF_ALTMODE", I, 0), ("GF_SOURCE", I, 0), ("GF_COUNT", I, -1),
    ("GF_MAX_HOR_DIST", F, 0.0), ("GF_MAX_VER_DIST", F, 0.0), ("GF_PREDICT", I, 0),
    ("BAT_LOW_THR", F, 0.15), ("BAT_CRIT_THR", F, 0.07), ("BAT_EMERGEN_THR", F, 0.05), ("BAT_AVRG_CURRENT", F, 15.0),
    ("SDLOG_MODE", I, 0), ("SDLOG_PROFILE", I, 1), ("SDLOG_MISSION", I, 0), ("SDLOG_BOOT_BAT", I, 0),
    ("SDLOG_DIRS_MAX", I, 0), ("SDLOG_UTC_OFFSET", I, 0), ("SDLOG_UUID", I, 1), ("SDLOG_BACKEND", I, 3),
    ("SDLOG_ALGORITHM", I, 2), ("SDLOG_EXCH_KEY", I, 2), ("SDLOG_KEY", I, 2), ("SDLOG_MAX_SIZE", I, 0),
    ("SENS_BOARD_ROT", I, 0), ("SENS_BOARD_X_OFF", F, 0.0), ("SENS_BOARD_Y_OFF", F, 0.0),
    ("SENS_BOARD_Z_OFF", F, 0.0), ("SENS_DPRES_OFF", F, 0.0), ("SENS_DPRES_ANSC", F, 0.0),
    ("SENS_EN_GPSSIM", I, 1), ("SENS_EN_BAROSIM", I, 1), ("SENS_EN_MAGSIM", I, 1), ("SENS_EN_ARSPDSIM", I, 0),
    ("SENS_FLOW_ROT", I, 0), ("SENS_FLOW_MINHGT", F, 0.08), ("SENS_FLOW_MAXHGT", F, 100.0),
    ("SENS_FLOW_MAXR", F, 8.0), ("SENS_FLOW_RATE", F, 70.0), ("SENS_IMU_MODE", I, 1), ("SENS_MAG_MODE", I, 1),
    ("SENS_MAG_AUTOCAL", I, 1), ("SENS_MAG_AUTOROT", I, 1), ("SENS_MAG_SIDES", I, 63), ("SENS_BAR_AUTOCAL", I, 1),
    ("SENS_BARO_QNH", F, 1013.25), ("SENS_BARO_RATE", F, 20.0), ("SENS_GPS_MASK", I, 7), ("SENS_GPS_PRIME", I, -1),
    ("SENS_GPS_TAU", F, 10.0), ("SENS_IMU_AUTOCAL", I, 1), ("SENS_IMU_CLPNOTI", I, 1), ("SENS_INT_BARO_EN", I, 1),
    ("SENS_EXT_I2C_PRB", I, 1), ("SENS_IMU_TEMP", F, 55.0), ("SENS_IMU_TEMP_FF", F, 0.05),
    ("SENS_IMU_TEMP_I", F, 0.025), ("SENS_IMU_TEMP_P", F, 1.0), ("SENS_TEMP_ID", I, 0),
    ("RC_MAP_ROLL", I, 0), ("RC_MAP_PITCH", I, 0), ("RC_MAP_YAW", I, 0), ("RC_MAP_THROTTLE", I, 0),
    ("RC_MAP_FLTMODE", I, 0), ("RC_MAP_FLTM_BTN", I, 0), ("RC_MAP_KILL_SW", I, 0), ("RC_MAP_ARM_SW", I, 0),
    ("RC_MAP_RETURN_SW", I, 0), ("RC_MAP_LOITER_SW", I, 0), ("RC_MAP_OFFB_SW", I, 0), ("RC_MAP_GEAR_SW", I, 0),
    ("RC_MAP_AUX1", I, 0), ("RC_MAP_AUX2", I, 0), ("RC_MAP_AUX3", I, 0), ("RC_MAP_AUX4", I, 0),
    ("RC_MAP_AUX5", I, 0), ("RC_MAP_AUX6", I, 0), ("RC_MAP_PARAM1", I, 0), ("RC_MAP_PARAM2", I, 0),
    ("RC_MAP_PARAM3", I, 0), ("RC_MAP_ENG_MOT", I, 0), ("RC_MAP_TRANS_SW", I, 0), ("RC_MAP_FAILSAFE", I, 0),
    ("RC_CHAN_CNT", I, 0), ("RC_FAILS_THR", I, 0), ("RC_RSSI_PWM_CHAN", I, 0), ("RC_RSSI_PWM_MAX", I, 1000),
    ("RC_RSSI_PWM_MIN", I, 2000), ("RC_ARMSWITCH_TH", F, 0.75), ("RC_KILLSWITCH_TH", F, 0.75),
    ("RC_RETURN_TH", F, 0.75), ("RC_LOITER_TH", F, 0.75), ("RC_OFFB_TH", F, 0.75), ("RC_GEAR_TH", F, 0.75),
    ("RC_ENG_MOT_TH", F, 0.75), ("RC_TRANS_TH", F, 0.75), ("RC_FLT_CUTOFF", F, 10.0), ("RC_FLT_SMP_RATE", F, 50.0),
    ("RC_PORT_CONFIG", I, 0), ("RC_INPUT_PROTO", I, -1), ("RC_CRSF_PRT_CFG", I, 0), ("RC_CRSF_TEL_EN", I, 0),
    ("MOT_SLEW_MAX", F, 0.0), ("MOT_ORDERING", I, 0), ("THR_MDL_FAC", F, 0.0), ("PWM_SBUS_MODE", I, 0),
    ("DSHOT_CONFIG", I, 0), ("DSHOT_3D_ENABLE", I, 0), ("DSHOT_MIN", F, 0.055), ("DSHOT_TEL_CFG", I, 0),
    ("DSHOT_BIDIR_EN", I, 0), ("DSHOT_3D_DEAD_H", I, 1000), ("DSHOT_3D_DEAD_L", I, 1000),
    ("UAVCAN_ENABLE", I, 0), ("UAVCAN_NODE_ID", I, 1), ("UAVCAN_BITRATE", I, 1000000),
    ("UAVCAN_ESC_IDLT", I, 1), ("UAVCAN_ESC_RATE", I, 50), ("UAVCAN_PUB_RTCM", I, 0),
    ("UAVCAN_SUB_GPS", I, 1), ("UAVCAN_SUB_MAG", I, 1), ("UAVCAN_SUB_BARO", I, 0), ("UAVCAN_SUB_FLOW", I, 0),
    ("UAVCAN_SUB_RNG", I, 0), ("UAVCAN_SUB_BAT", I, 0), ("UAVCAN_SUB_IMU", I, 0), ("UAVCAN_SUB_ASPD", I, 0),
    ("GPS_1_CONFIG", I, 201), ("GPS_2_CONFIG", I, 0), ("GPS_1_PROTOCOL", I, 1), ("GPS_2_PROTOCOL", I, 1),
    ("GPS_1_GNSS", I, 0), ("GPS_2_GNSS", I, 0), ("GPS_DUMP_COMM", I, 0), ("GPS_UBX_DYNMODEL", I, 7),
    ("GPS_UBX_MODE", I, 0), ("GPS_UBX_BAUD2", I, 230400), ("GPS_YAW_OFFSET", F, 0.0), ("GPS_SAT_INFO", I, 0),
    ("GPS_PITCH_OFFSET", F, 0.0), ("GPS_UBX_CFG_INTF", I, 0), ("GPS_CFG_WIPE", I, 0),
    ("SIM_BAT_DRAIN", F, 60.0), ("SIM_BAT_MIN_PCT", F, 50.0), ("SIM_BAT_ENABLE", I, 1), ("SIM_GPS_USED", I, 10),
    ("SIM_MAG_OFFSET_X", F, 0.0), ("SIM_MAG_OFFSET_Y", F, 0.0), ("SIM_MAG_OFFSET_Z", F, 0.0),
    ("SIM_ARSPD_FAIL", I, 0), ("SIM_AGP_FAIL", I, 0),
    ("TRIG_MODE", I, 0), ("TRIG_INTERFACE", I, 4), ("TRIG_INTERVAL", F, 40.0), ("TRIG_POLARITY", I, 0),
    ("TRIG_ACT_TIME", F, 40.0), ("TRIG_DISTANCE", F, 25.0), ("TRIG_PINS", I, 56), ("TRIG_MIN_INTERVA", F, 1.0),
    ("MNT_MODE_IN", I, -1), ("MNT_MODE_OUT", I, 0), ("MNT_MAN_PITCH", I, 0), ("MNT_MAN_ROLL", I, 0),
    ("MNT_MAN_YAW", I, 0), ("MNT_RANGE_PITCH", F, 90.0), ("MNT_RANGE_ROLL", F, 90.0), ("MNT_RANGE_YAW", F, 360.0),
    ("MNT_OFF_PITCH", F, 0.0), ("MNT_OFF_ROLL", F, 0.0), ("MNT_OFF_YAW", F, 0.0), ("MNT_DO_STAB", I, 0),
    ("MNT_RC_IN_MODE", I, 1), ("MNT_MAV_SYSID", I, 1), ("MNT_MAV_COMPID", I, 154), ("MNT_LND_P_MIN", F, -90.0),
    ("MNT_LND_P_MAX", F, 90.0), ("MNT_TAU", F, 0.3), ("MNT_RATE_PITCH", F, 30.0), ("MNT_RATE_YAW", F, 30.0),
    ("ASPD_PRIMARY", I, 1), ("ASPD_DO_CHECKS", I, 7), ("ASPD_FALLBACK", I, 0), ("ASPD_SCALE_1", F, 1.0),
    ("ASPD_SCALE_2", F, 1.0), ("ASPD_SCALE_3", F, 1.0), ("ASPD_WERR_THR", F, 0.55), ("ASPD_FS_INNOV", F, 1.0),
    ("ASPD_FS_INTEG", F, 10.0), ("ASPD_FS_T_START", I, -1), ("ASPD_FS_T_STOP", I, 2), ("ASPD_SCALE_APPLY", I, 2),
    ("ASPD_WIND_NSD", F, 0.01), ("ASPD_SCALE_NSD", F, 0.0001), ("ASPD_TAS_GATE", I, 3), ("ASPD_BETA_GATE", I, 1),
    ("ASPD_TAS_NOISE", F, 1.4), ("ASPD_BETA_NOISE", F, 0.3),
    ("HTE_HT_NOISE", F, 0.0036), ("HTE_ACC_GATE", F, 3.0), ("HTE_HT_ERR_INIT", F, 0.1), ("HTE_VXY_THR", F, 10.0),
    ("HTE_VZ_THR", F, 2.0),
    ("FD_FAIL_P", I, 60), ("FD_FAIL_R", I, 60), ("FD_FAIL_P_TTRI", F, 0.3), ("FD_FAIL_R_TTRI", F, 0.3),
    ("FD_EXT_ATS_EN", I, 0), ("FD_EXT_ATS_TRIG", I, 1900), ("FD_ESCS_EN", I, 1), ("FD_IMB_PROP_THR", I, 30),
    ("FD_ACT_EN", I, 1), ("FD_ACT_MOT_THR", F, 0.2), ("FD_ACT_MOT_C2T", F, 2.0), ("FD_ACT_MOT_TOUT", I, 100),
    ("FD_ACT_LOW_OFF", F, 0.1), ("FD_ACT_HIGH_OFF", F, 0.5),
    ("EV_TSK_STAT_DIS", I, 0), ("EV_TSK_RC_LOSS", I, 0), ("CBRK_SUPPLY_CHK", I, 0), ("CBRK_IO_SAFETY", I, 22027),
    ("CBRK_USB_CHK", I, 197848), ("CBRK_FLIGHTTERM", I, 121212), ("CBRK_BUZZER", I, 0), ("CBRK_VTOLARMING", I, 0),
    ("UXRCE_DDS_CFG", I, 0), ("UXRCE_DDS_DOM_ID", I, 0), ("UXRCE_DDS_KEY", I, 1), ("UXRCE_DDS_PTCFG", I, 0),
    ("UXRCE_DDS_SYNCC", I, 0), ("UXRCE_DDS_SYNCT", I, 1), ("UXRCE_DDS_AG_IP", I, 2130706433), ("UXRCE_DDS_PRT", I, 8888),
    ("UXRCE_DDS_NS_IDX", I, -1), ("UXRCE_DDS_FLCTRL", I, 0), ("UXRCE_DDS_TX_TO", I, 3), ("UXRCE_DDS_RX_TO", I, -1),
    ("BAT_N_CELLS", I, 0),
]

_MPC = [
    ("MPC_XY_P", F, 0.95), ("MPC_Z_P", F, 1.0), ("MPC_XY_VEL_P_ACC", F, 1.8), ("MPC_XY_VEL_I_ACC", F, 0.4),
    ("MPC_XY_VEL_D_ACC", F, 0.2), ("MPC_Z_VEL_P_ACC", F, 4.0), ("MPC_Z_VEL_I_ACC", F, 2.0),
    ("MPC_Z_VEL_D_ACC", F, 0.0), ("MPC_XY_VEL_MAX", F, 12.0), ("MPC_XY_CRUISE", F, 5.0), ("MPC_Z_V_AUTO_UP", F, 3.0),
    ("MPC_Z_V_AUTO_DN", F, 1.5), ("MPC_Z_VEL_MAX_UP", F, 3.0), ("MPC_Z_VEL_MAX_DN", F, 1.5), ("MPC_TILTMAX_AIR", F, 45.0),
    ("MPC_TILTMAX_LND", F, 12.0), ("MPC_THR_HOVER", F, 0.5), ("MPC_THR_MIN", F, 0.12), ("MPC_THR_MAX", F, 1.0),
    ("MPC_MANTHR_MIN", F, 0.08), ("MPC_THR_CURVE", I, 0), ("MPC_THR_XY_MARG", F, 0.3), ("MPC_USE_HTE", I, 1),
    ("MPC_ACC_HOR", F, 3.0), ("MPC_ACC_HOR_MAX", F, 5.0), ("MPC_ACC_UP_MAX", F, 4.0), ("MPC_ACC_DOWN_MAX", F, 3.0),
    ("MPC_JERK_AUTO", F, 4.0), ("MPC_JERK_MAX", F, 8.0), ("MPC_LAND_SPEED", F, 0.7), ("MPC_LAND_CRWL", F, 0.3),
    ("MPC_LAND_ALT1", F, 10.0), ("MPC_LAND_ALT2", F, 5.0), ("MPC_LAND_ALT3", F, 1.0), ("MPC_LAND_RC_HELP", I, 0),
    ("MPC_LAND_RADIUS", F, 1000.0), ("MPC_TKO_SPEED", F, 1.5), ("MPC_TKO_RAMP_T", F, 3.0), ("MPC_SPOOLUP_TIME", F, 1.0),
    ("MPC_POS_MODE", I, 4), ("MPC_ALT_MODE", I, 0), ("MPC_HOLD_DZ", F, 0.1), ("MPC_HOLD_MAX_XY", F, 0.8),
    ("MPC_HOLD_MAX_Z", F, 0.6), ("MPC_MAN_TILT_MAX", F, 35.0), ("MPC_MAN_Y_MAX", F, 150.0), ("MPC_MAN_Y_TAU", F, 0.08),
    ("MPC_VEL_MANUAL", F, 10.0), ("MPC_VEL_MAN_BACK", F, -1.0), ("MPC_VEL_MAN_SIDE", F, -1.0),
    ("MPC_XY_MAN_EXPO", F, 0.6), ("MPC_Z_MAN_EXPO", F, 0.6), ("MPC_YAW_EXPO", F, 0.6), ("MPC_VELD_LP", F, 5.0),
    ("MPC_XY_ERR_MAX", F, 2.0), ("MPC_XY_TRAJ_P", F, 0.5), ("MPC_YAWRAUTO_MAX", F, 45.0), ("MPC_YAWRAUTO_ACC", F, 20.0),
    ("MPC_LAND_VEL_XY", F, 10.0), ("MPC_Z_V_AUTO", F, 3.0),
    ("MPC_VEL_LP_TAU", F, 0.0), ("MPC_VEL_NF_FRQ", F, 0.0), ("MPC_VEL_NF_BW", F, 5.0),
]

_EKF2 = [
    ("EKF2_EN", I, 1), ("EKF2_PREDICT_US", I, 10000), ("EKF2_DELAY_MAX", F, 200.0), ("EKF2_MULTI_IMU", I, 0),
    ("EKF2_MULTI_MAG", I, 0), ("EKF2_IMU_CTRL", I, 7), ("EKF2_HGT_REF", I, 1), ("EKF2_BARO_CTRL", I, 1),
    ("EKF2_GPS_CTRL", I, 7), ("EKF2_GPS_CHECK", I, 245), ("EKF2_GPS_DELAY", F, 110.0), ("EKF2_GPS_POS_X", F, 0.0),
    ("EKF2_GPS_POS_Y", F, 0.0), ("EKF2_GPS_POS_Z", F, 0.0), ("EKF2_GPS_P_NOISE", F, 0.5), ("EKF2_GPS_V_NOISE", F, 0.3),
    ("EKF2_GPS_P_GATE", F, 5.0), ("EKF2_GPS_V_GATE", F, 5.0), ("EKF2_GPS_MODE", I, 0), ("EKF2_REQ_EPH", F, 3.0),
    ("EKF2_REQ_EPV", F, 5.0), ("EKF2_REQ_SACC", F, 0.5), ("EKF2_REQ_NSATS", I, 6), ("EKF2_REQ_PDOP", F, 2.5),
    ("EKF2_REQ_HDRIFT", F, 0.1), ("EKF2_REQ_VDRIFT", F, 0.2), ("EKF2_REQ_FIX", I, 3), ("EKF2_REQ_GPS_H", F, 10.0),
    ("EKF2_MAG_TYPE", I, 0), ("EKF2_MAG_DELAY", F, 0.0), ("EKF2_MAG_GATE", F, 3.0), ("EKF2_MAG_NOISE", F, 0.05),
    ("EKF2_MAG_DECL", F, 0.0), ("EKF2_MAG_ACCLIM", F, 0.5), ("EKF2_MAG_CHECK", I, 1), ("EKF2_MAG_CHK_STR", F, 0.2),
    ("EKF2_MAG_CHK_INC", F, 20.0), ("EKF2_MAG_E_NOISE", F, 0.001), ("EKF2_MAG_B_NOISE", F, 0.0001),
    ("EKF2_DECL_TYPE", I, 1), ("EKF2_HEAD_NOISE", F, 0.3), ("EKF2_BARO_DELAY", F, 0.0), ("EKF2_BARO_NOISE", F, 3.5),
    ("EKF2_BARO_GATE", F, 5.0), ("EKF2_GND_EFF_DZ", F, 4.0), ("EKF2_GND_MAX_HGT", F, 0.5), ("EKF2_PCOEF_XP", F, 0.0),
    ("EKF2_PCOEF_XN", F, 0.0), ("EKF2_PCOEF_YP", F, 0.0), ("EKF2_PCOEF_YN", F, 0.0), ("EKF2_PCOEF_Z", F, 0.0),
    ("EKF2_ASPD_MAX", F, 20.0), ("EKF2_OF_CTRL", I, 1), ("EKF2_OF_DELAY", F, 20.0), ("EKF2_OF_N_MIN", F, 0.15),
    ("EKF2_OF_N_MAX", F, 0.5), ("EKF2_OF_QMIN", I, 1), ("EKF2_OF_QMIN_GND", I, 0), ("EKF2_OF_GATE", F, 3.0),
    ("EKF2_OF_POS_X", F, 0.0), ("EKF2_OF_POS_Y", F, 0.0), ("EKF2_OF_POS_Z", F, 0.0), ("EKF2_OF_GYR_SRC", I, 0),
    ("EKF2_RNG_CTRL", I, 1), ("EKF2_RNG_DELAY", F, 5.0), ("EKF2_RNG_NOISE", F, 0.1), ("EKF2_RNG_SFE", F, 0.05),
    ("EKF2_RNG_GATE", F, 5.0), ("EKF2_RNG_PITCH", F, 0.0), ("EKF2_RNG_A_VMAX", F, 1.0), ("EKF2_RNG_A_HMAX", F, 5.0),
    ("EKF2_RNG_QLTY_T", F, 1.0), ("EKF2_RNG_K_GATE", F, 1.0), ("EKF2_RNG_POS_X", F, 0.0), ("EKF2_RNG_POS_Y", F, 0.0),
    ("EKF2_RNG_POS_Z", F, 0.0), ("EKF2_RNG_FOG", F, 3.0), ("EKF2_MIN_RNG", F, 0.1), ("EKF2_TERR_NOISE", F, 5.0),
    ("EKF2_TERR_GRAD", F, 0.5), ("EKF2_EV_CTRL", I, 0), ("EKF2_EV_DELAY", F, 0.0), ("EKF2_EV_NOISE_MD", I, 0),
    ("EKF2_EV_QMIN", I, 0), ("EKF2_EVP_NOISE", F, 0.1), ("EKF2_EVV_NOISE", F, 0.1), ("EKF2_EVA_NOISE", F, 0.1),
    ("EKF2_EVP_GATE", F, 5.0), ("EKF2_EVV_GATE", F, 3.0), ("EKF2_EV_POS_X", F, 0.0), ("EKF2_EV_POS_Y", F, 0.0),
    ("EKF2_EV_POS_Z", F, 0.0), ("EKF2_GYR_NOISE", F, 0.015), ("EKF2_ACC_NOISE", F, 0.35), ("EKF2_GYR_B_NOISE", F, 0.001),
    ("EKF2_ACC_B_NOISE", F, 0.003), ("EKF2_GYR_B_LIM", F, 0.15), ("EKF2_ABL_LIM", F, 0.4), ("EKF2_ABL_ACCLIM", F, 25.0),
    ("EKF2_ABL_GYRLIM", F, 3.0), ("EKF2_ABL_TAU", F, 0.5), ("EKF2_ABIAS_INIT", F, 0.2), ("EKF2_GBIAS_INIT", F, 0.1),
    ("EKF2_ANGERR_INIT", F, 0.1), ("EKF2_WIND_NSD", F, 0.05), ("EKF2_NOAID_TOUT", I, 5000000), ("EKF2_NOAID_NOISE", F, 10.0),
    ("EKF2_IMU_POS_X", F, 0.0), ("EKF2_IMU_POS_Y", F, 0.0), ("EKF2_IMU_POS_Z", F, 0.0), ("EKF2_BCOEF_X", F, 100.0),
    ("EKF2_BCOEF_Y", F, 100.0), ("EKF2_MCOEF", F, 0.15), ("EKF2_DRAG_CTRL", I, 0), ("EKF2_DRAG_NOISE", F, 2.5),
    ("EKF2_TAS_GATE", F, 5.0), ("EKF2_BETA_GATE", F, 5.0), ("EKF2_BETA_NOISE", F, 0.3), ("EKF2_FUSE_BETA", I, 0),
    ("EKF2_ARSP_THR", F, 0.0), ("EKF2_EAS_NOISE", F, 1.4), ("EKF2_HDG_GATE", F, 2.6), ("EKF2_SYNT_MAG_Z", I, 0),
    ("EKF2_GSF_TAS", F, 15.0), ("EKF2_SEL_ERR_RED", F, 0.2), ("EKF2_SEL_IMU_RAT", F, 7.0),
    ("EKF2_SEL_IMU_ANG", F, 15.0), ("EKF2_SEL_IMU_ACC", F, 1.0), ("EKF2_SEL_IMU_VEL", F, 2.0), ("EKF2_LOG_VERBOSE", I, 1),
    ("EKF2_AVEL_DELAY", F, 5.0), ("EKF2_AGP_CTRL", I, 0), ("EKF2_AGP_DELAY", F, 0.0), ("EKF2_AGP_NOISE", F, 1.0),
    ("EKF2_AGP_GATE", F, 3.0), ("EKF2_GRAV_NOISE", F, 1.0), ("EKF2_GPS_YAW_OFF", F, 0.0),
]


def _indexed() -> list[tuple[str, ParamType, float | int]]:
    out: list[tuple[str, ParamType, float | int]] = []
    quad = {0: (0.25, 0.25), 1: (-0.25, -0.25), 2: (0.25, -0.25), 3: (-0.25, 0.25)}
    for i in range(12):
        px, py = quad.get(i, (0.0, 0.0))
        out += [(f"CA_ROTOR{i}_PX", F, px), (f"CA_ROTOR{i}_PY", F, py), (f"CA_ROTOR{i}_PZ", F, 0.0),
                (f"CA_ROTOR{i}_CT", F, 6.5), (f"CA_ROTOR{i}_KM", F, 0.05 if i % 2 == 0 else -0.05),
                (f"CA_ROTOR{i}_AX", F, 0.0), (f"CA_ROTOR{i}_AY", F, 0.0), (f"CA_ROTOR{i}_AZ", F, -1.0),
                (f"CA_ROTOR{i}_TILT", I, 0)]
    for i in range(4):
        out += [(f"CA_SV_TL{i}_MAXA", F, 90.0), (f"CA_SV_TL{i}_MINA", F, 0.0), (f"CA_SV_TL{i}_TD", I, 0),
                (f"CA_SV_TL{i}_CT", I, 0)]
    for i in range(8):
        out += [(f"CA_SV_CS{i}_TYPE", I, 0), (f"CA_SV_CS{i}_TRQ_R", F, 0.0), (f"CA_SV_CS{i}_TRQ_P", F, 0.0),
                (f"CA_SV_CS{i}_TRQ_Y", F, 0.0), (f"CA_SV_CS{i}_TRIM", F, 0.0), (f"CA_SV_CS{i}_FLAP", F, 0.0)]
    for i in range(1, 9):
        out += [(f"PWM_MAIN_FUNC{i}", I, 100 + i if i <= 4 else 0), (f"PWM_MAIN_MIN{i}", I, 1000),
                (f"PWM_MAIN_MAX{i}", I, 2000), (f"PWM_MAIN_DIS{i}", I, 900), (f"PWM_MAIN_FAIL{i}", I, -1),
                (f"PWM_AUX_FUNC{i}", I, 0), (f"PWM_AUX_MIN{i}", I, 1000),
                (f"PWM_AUX_MAX{i}", I, 2000), (f"PWM_AUX_DIS{i}", I, 900), (f"PWM_AUX_FAIL{i}", I, -1),
                (f"UAVCAN_EC_FUNC{i}", I, 0), (f"UAVCAN_EC_MIN{i}", I, 1), (f"UAVCAN_EC_MAX{i}", I, 8191),
                (f"SIM_GZ_EC_FUNC{i}", I, 0), (f"SIM_GZ_EC_MIN{i}", I, 0), (f"SIM_GZ_EC_MAX{i}", I, 1000)]
    out += [("PWM_MAIN_REV", I, 0), ("PWM_AUX_REV", I, 0), ("UAVCAN_EC_REV", I, 0)]
    for i in range(4):
        out += [(f"PWM_MAIN_TIM{i}", I, 400), (f"PWM_AUX_TIM{i}", I, 400)]
    for i in range(1, 19):
        out += [(f"RC{i}_MIN", F, 1000.0), (f"RC{i}_MAX", F, 2000.0), (f"RC{i}_TRIM", F, 1500.0),
                (f"RC{i}_REV", F, 1.0), (f"RC{i}_DZ", F, 10.0)]
    for i in range(3):
        out += [(f"CAL_ACC{i}_ID", I, 0), (f"CAL_ACC{i}_PRIO", I, -1), (f"CAL_ACC{i}_ROT", I, -1)]
        out += [(f"CAL_ACC{i}_{a}OFF", F, 0.0) for a in "XYZ"] + [(f"CAL_ACC{i}_{a}SCALE", F, 1.0) for a in "XYZ"]
        out += [(f"CAL_GYRO{i}_ID", I, 0), (f"CAL_GYRO{i}_PRIO", I, -1), (f"CAL_GYRO{i}_ROT", I, -1)]
        out += [(f"CAL_GYRO{i}_{a}OFF", F, 0.0) for a in "XYZ"]
        out += [(f"CAL_BARO{i}_ID", I, 0), (f"CAL_BARO{i}_PRIO", I, -1), (f"CAL_BARO{i}_OFF", F, 0.0)]
        out += [(f"TC_A{i}_ID", I, 0), (f"TC_A{i}_TMIN", F, 0.0), (f"TC_A{i}_TMAX", F, 100.0), (f"TC_A{i}_TREF", F, 25.0),
                (f"TC_G{i}_ID", I, 0), (f"TC_G{i}_TMIN", F, 0.0), (f"TC_G{i}_TMAX", F, 100.0), (f"TC_G{i}_TREF", F, 25.0),
                (f"TC_B{i}_ID", I, 0), (f"TC_B{i}_TMIN", F, 5.0), (f"TC_B{i}_TMAX", F, 75.0), (f"TC_B{i}_TREF", F, 40.0)]
    for i in range(4):
        out += [(f"CAL_MAG{i}_ID", I, 0), (f"CAL_MAG{i}_PRIO", I, -1), (f"CAL_MAG{i}_ROT", I, -1)]
        out += [(f"CAL_MAG{i}_{a}OFF", F, 0.0) for a in "XYZ"] + [(f"CAL_MAG{i}_{a}SCALE", F, 1.0) for a in "XYZ"]
        out += [(f"CAL_MAG{i}_{a}ODIAG", F, 0.0) for a in "XYZ"] + [(f"CAL_MAG{i}_{a}COMP", F, 0.0) for a in "XYZ"]
    out += [("CAL_MAG_COMP_TYP", I, 0)]
    for i in range(3):
        out += [(f"MAV_{i}_CONFIG", I, 0), (f"MAV_{i}_MODE", I, 0), (f"MAV_{i}_RATE", I, 1200),
                (f"MAV_{i}_FORWARD", I, 0), (f"MAV_{i}_RADIO_CTL", I, 1), (f"MAV_{i}_FLOW_CTRL", I, 2),
                (f"MAV_{i}_UDP_PRT", I, 14556), (f"MAV_{i}_REMOTE_PRT", I, 14550), (f"MAV_{i}_BROADCAST", I, 0),
                (f"MAV_{i}_HL_FREQ", F, 0.0)]
    for b in (1, 2):
        out += [(f"BAT{b}_SOURCE", I, 0), (f"BAT{b}_N_CELLS", I, 0), (f"BAT{b}_V_CHARGED", F, 4.05),
                (f"BAT{b}_V_EMPTY", F, 3.6), (f"BAT{b}_V_LOAD_DROP", F, 0.1), (f"BAT{b}_R_INTERNAL", F, -1.0),
                (f"BAT{b}_CAPACITY", F, -1.0), (f"BAT{b}_V_DIV", F, -1.0), (f"BAT{b}_A_PER_V", F, -1.0),
                (f"BAT{b}_V_CHANNEL", I, -1), (f"BAT{b}_I_CHANNEL", I, -1), (f"BAT{b}_I_OVERWRITE", F, 0.0)]
    for s in ("GPS1", "GPS2", "TEL1", "TEL2", "TEL3", "TEL4", "URT6", "RC", "EXT2", "WIFI"):
        out.append((f"SER_{s}_BAUD", I, 57600 if s.startswith("TEL") else 0))
    for i in range(8):
        out += [(f"CA_R{i}_SLEW", F, 0.0)]
    out += [(f"ICE_{k}", F, 0.0) for k in ("STRT_DUR", "MIN_RUN_RPM", "IGN_DELAY", "STRT_ATTEMPT")]
    return out


@functools.lru_cache(maxsize=4)
def _table_overlay(version: str) -> dict:
    try:
        from tricopter_gcs.px4.metadata import param_table  # optional: without it the overlay is empty
    except ImportError:
        return {}
    try:
        return dict(param_table(version))
    except Exception:  # a table not (yet) present for that version
        return {}


def default_px4_params(version: str = "1.16", use_metadata: bool = True) -> ParamSet:
    """About 1,000 PX4 parameters with PX4's types and typical defaults (airframe 10016-like quad)."""
    rows: dict[str, tuple[ParamType, float | int]] = {}
    for name, t, v in _EXPLICIT + _MPC + _EKF2 + _indexed():
        rows.setdefault(name, (t, v))
    if use_metadata:
        for name, meta in _table_overlay(version).items():
            t = ParamType.from_code(meta.type)
            d = meta.default
            if t is ParamType.INT32:
                d = int(d)
            if name in rows and rows[name][0] is t and name in ("CA_ROTOR_COUNT", "SYS_AUTOSTART", "MAV_TYPE",
                                                                  "CA_ROTOR0_PX", "CA_ROTOR0_PY"):
                continue  # keep the quad airframe's values
            rows[name] = (t, d)
    return ParamSet(PX4Param(n, v, t) for n, (t, v) in sorted(rows.items()))
