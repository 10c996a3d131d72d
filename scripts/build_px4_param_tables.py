#!/usr/bin/env python3
"""Write the project's PX4 parameter tables (tricopter_gcs/px4/tables/params-v1.1x.json).

Usage: scripts/build_px4_param_tables.py PX4_PARAMETERS_JSON

PX4_PARAMETERS_JSON is the parameter metadata PX4's build publishes for release v1.16.0 (``parameters.json``,
generated from each module's module.yaml / *_params.c; the docs.px4.io parameter reference is rendered
from the same data). From it the script takes the parameters the toolkit generates or that a tricopter
configuration sets (SELECT below), adds the hardware-only output parameters a SITL build does not list
(written by hand from src/drivers/pwm_out/module.yaml), and derives the v1.14 and v1.15 tables by applying
the differences listed in VERSION_CHANGES (each with its source). Run it once when the selection changes;
the result is committed and checked by tests/px4/test_px4_metadata.py.
"""
from __future__ import annotations

import json
import re
import sys
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "tricopter_gcs" / "px4" / "tables"

SELECT = re.compile(
    r"^(CA_(AIRFRAME|METHOD|FAILURE_MODE|R_REV|ROTOR_COUNT|SV_TL_COUNT|MAX_SVO_THROW)$"
    r"|CA_ROTOR[0-7]_(PX|PY|PZ|AX|AY|AZ|CT|KM|TILT)$|CA_R[0-7]_SLEW$|CA_SV[0-7]_SLEW$"
    r"|CA_SV_TL[0-3]_(CT|MINA|MAXA|TD)$"
    r"|MC_(?!AT_|ORBIT_|SLOW_)|MPC_|PWM_MAIN_FUNC[1-8]$|PWM_MAIN_REV$"
    r"|SYS_(AUTOSTART|AUTOCONFIG|HITL|HAS_GPS|HAS_MAG|HAS_BARO|HAS_NUM_DIST|HAS_NUM_OF|VEHICLE_RESP|BL_UPDATE)$"
    r"|EKF2_(OF_|RNG_|HGT_REF$|GPS_CTRL$|BARO_CTRL$|BARO_NOISE$|GND_EFF_DZ$|GND_MAX_HGT$|TERR_NOISE$|EV_CTRL$|MAG_TYPE$|GPS_DELAY$|MULTI_IMU$|MIN_RNG$|IMU_POS_)"
    r"|SENS_FLOW_|SENS_IMU_MODE$|IMU_INTEG_RATE$|IMU_GYRO_RATEMAX$"
    r"|COM_ARM_|COM_DISARM_(PRFLT|LAND)$|COM_RC_IN_MODE$|COM_RCL_EXCEPT$|COM_OF_LOSS_T$|COM_PREARM_MODE$"
    r"|NAV_RCL_ACT$|NAV_DLL_ACT$|COM_LOW_BAT_ACT$|CBRK_SUPPLY_CHK$|CBRK_IO_SAFETY$|CBRK_USB_CHK$"
    r"|MIS_TAKEOFF_ALT$|NAV_MC_ALT_RAD$|THR_MDL_FAC$|MAV_TYPE$|MAV_SYS_ID$|MAV_COMP_ID$|LNDMC_|SDLOG_PROFILE$|SDLOG_MODE$)"
)

# Hardware-only outputs (src/drivers/pwm_out/module.yaml: disarmed 800-2200 default 1000; min 800-1400
# default 1000; max 1600-2200 default 2000; timer param enum -5..400 default 400, reboot required).
def hardware_pwm() -> dict[str, dict]:
    out: dict[str, dict] = {}
    for i in range(1, 9):
        out[f"PWM_MAIN_DIS{i}"] = dict(type="INT32", default=1000, min=800, max=2200, unit="us",
                                       description=f"PWM MAIN {i} disarmed value")
        out[f"PWM_MAIN_MIN{i}"] = dict(type="INT32", default=1000, min=800, max=1400, unit="us",
                                       description=f"PWM MAIN {i} minimum value")
        out[f"PWM_MAIN_MAX{i}"] = dict(type="INT32", default=2000, min=1600, max=2200, unit="us",
                                       description=f"PWM MAIN {i} maximum value")
    for t in range(0, 4):
        out[f"PWM_MAIN_TIM{t}"] = dict(type="INT32", default=400, min=-5, max=2000, unit="Hz",
                                       reboot_required=True,
                                       description=f"Output protocol of PWM MAIN timer group {t} "
                                       "(-5 DShot150, -4 DShot300, -3 DShot600, -1 OneShot, >0 PWM Hz)")
    return out


# Differences of older releases, applied on top of the v1.16 entries (version -> name -> change; None
# removes the parameter). Sources: PX4 docs/en/releases/1.15.md and 1.16.md, the module yaml history.
_WO_GPS_OLD = {"values": {"0": "Require GPS lock to arm", "1": "Allow arming without GPS"},
               "description": "Arming without GPS"}

VERSION_CHANGES: dict[str, dict[str, dict | None]] = {
    "1.15": {
        # "ekf2: Optical flow enabled by default" (PX4-Autopilot#23436, release notes 1.16): 0 -> 1 in v1.16.
        "EKF2_OF_CTRL": {"default": 0},
        # "[Multirotor] add yaw torque low pass filter" (#24173, release notes 1.16).
        "MC_YAW_TQ_CUTOFF": None,
        # "Optical flow scaling factor - SENS_FLOW_SCALE" (#23936, release notes 1.16).
        "SENS_FLOW_SCALE": None,
        # flow gyro source selection: first seen with v1.16 (UNCONFIRMED for v1.15).
        "EKF2_OF_GYR_SRC": None,
        # docs/px4-facts.md A: before v1.16 COM_ARM_WO_GPS is 0 = require GPS, 1 = allow.
        "COM_ARM_WO_GPS": _WO_GPS_OLD,
    },
    "1.14": {
        "EKF2_OF_CTRL": {"default": 0},
        "MC_YAW_TQ_CUTOFF": None,
        "SENS_FLOW_SCALE": None,
        "EKF2_OF_GYR_SRC": None,
        "COM_ARM_WO_GPS": _WO_GPS_OLD,
        # EKF2_RNG_FOG (fog detection) arrived with v1.15 (UNCONFIRMED).
        "EKF2_RNG_FOG": None,
        # mag type "Init" (6) is new in v1.15 (release notes 1.15, Estimation/Mag).
        "EKF2_MAG_TYPE": {"values": {"0": "Automatic", "1": "Magnetic heading", "5": "None"}},
    },
}


def convert(p: dict) -> dict:
    e = {
        "type": {"Int32": "INT32", "Float": "FLOAT"}[p["type"]],
        "default": p["default"],
    }
    if "min" in p:
        e["min"] = p["min"]
    if "max" in p:
        e["max"] = p["max"]
    if p.get("units"):
        e["unit"] = p["units"]
    if p.get("rebootRequired"):
        e["reboot_required"] = True
    e["description"] = p.get("shortDesc", "")
    if p.get("values"):
        e["values"] = {str(v["value"]): v["description"] for v in p["values"]}
    return e


def main(argv: list[str]) -> int:
    meta = json.loads(Path(argv[1]).read_text())
    sel = {p["name"]: convert(p) for p in meta["parameters"] if SELECT.match(p["name"])}
    for name, e in hardware_pwm().items():
        sel.setdefault(name, e)
    base = dict(sorted(sel.items()))
    tables = {"1.16": base}
    for v in ("1.15", "1.14"):
        t = {k: dict(e) for k, e in base.items()}
        for name, change in VERSION_CHANGES[v].items():
            if change is None:
                t.pop(name, None)
            else:
                t[name].update(change)
        tables[v] = t
    for v, t in tables.items():
        doc = {
            "px4_version": v,
            "source": "PX4 v1.16.0 parameter metadata (parameters.json generated by PX4's build from module.yaml/"
            "*_params.c; docs.px4.io parameter reference); PWM_MAIN_DIS/MIN/MAX/TIM from "
            "src/drivers/pwm_out/module.yaml"
            + ("" if v == "1.16" else f"; v{v} differences applied by scripts/build_px4_param_tables.py"),
            "notes": {k: (f"changed: {sorted(c)}" if c is not None else "absent in this version")
                      for k, c in VERSION_CHANGES.get(v, {}).items()},
            "parameters": t,
        }
        (OUT / f"params-v{v}.json").write_text(json.dumps(doc, indent=1, sort_keys=False) + "\n")
        print(f"v{v}: {len(t)} parameters")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
