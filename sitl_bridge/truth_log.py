"""The ground-truth CSV: one row of the plant per simulation step, one file per session.

A file is written under a temporary name and renamed into place when the session ends, so a reader never
sees half a log. Session k > 1 of a bridge writes ``<stem>_k<suffix>`` beside the first session's file.
"""
from __future__ import annotations

import datetime
import logging
import os
from pathlib import Path

import numpy as np

from tricopter_gcs.model.frames import quat_to_euler

__all__ = ["GroundTruthLog", "csv_columns", "default_log_path", "session_log_path"]

# the bridge's one logger: the CLI shows its INFO lines
log = logging.getLogger("sitl_bridge.bridge")

_CSV_COLUMNS = (
    "t_s,x_m,y_m,z_m,vn_m_s,ve_m_s,vd_m_s,qw,qx,qy,qz,roll_rad,pitch_rad,yaw_rad,p_rad_s,q_rad_s,r_rad_s,"
    "w1_rad_s,w2_rad_s,w3_rad_s,alpha_rad,u_motor1,u_motor2,u_motor3,u_servo,"
    "{feet}feet_in_contact,armed,landed"
)


def csv_columns(n_feet: int) -> str:
    """The ground-truth header: per foot ``foot<i>_normal_force_n`` (the step's mean normal force, N), then
    how many feet touch, armed, and landed (all feet in contact, at rest: ``PlantState.landed``)."""
    return _CSV_COLUMNS.format(feet="".join(f"foot{i + 1}_normal_force_n," for i in range(n_feet)))


def _csv_row_format(n_feet: int) -> str:
    return ",".join(["%.6f"] + ["%.6f"] * 20 + ["%.5f"] * 4 + ["%.4f"] * n_feet + ["%d", "%d", "%d"]) + "\n"


def default_log_path(folder: str | os.PathLike[str]) -> Path:
    """``folder/sitl-groundtruth-<UTC time>.csv``: the log of a bridge not given a file name."""
    stamp = f"{datetime.datetime.now(datetime.timezone.utc):%Y%m%dT%H%M%SZ}"
    return Path(folder) / f"sitl-groundtruth-{stamp}.csv"


def session_log_path(log_path: str | os.PathLike[str], session: int) -> Path:
    """The file of ``session`` (1, 2, ...): ``log_path`` itself for the first, ``<stem>_<session>`` after."""
    p = Path(log_path)
    return p if session <= 1 else p.with_name(f"{p.stem}_{session}{p.suffix}")


class GroundTruthLog:
    """CSV of the plant at every step, written to a temporary file and renamed into place on close."""

    def __init__(self, path: Path, n_feet: int = 3) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        self.fh = open(self.tmp, "w", encoding="utf-8", buffering=1 << 16)
        self.fh.write(csv_columns(n_feet) + "\n")
        self._fmt = _csv_row_format(n_feet)

    def row(self, t_s: float, x: np.ndarray, act: np.ndarray, u: tuple[float, float, float, float],
            armed: bool, landed: bool, foot_forces_n: np.ndarray = (), feet_in_contact: int = 0) -> None:
        e = quat_to_euler(x[6:10])
        self.fh.write(self._fmt % (t_s, x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], e[0], e[1], e[2],
                                   x[10], x[11], x[12], act[0], act[1], act[2], act[3], u[0], u[1], u[2], u[3],
                                   *foot_forces_n, feet_in_contact, armed, landed))

    def close(self) -> None:
        try:
            self.fh.flush()
            os.fsync(self.fh.fileno())
            self.fh.close()
            os.replace(self.tmp, self.path)
            log.info("ground truth written to %s", self.path)
        except OSError as exc:
            log.error("cannot write the ground-truth log %s: %s", self.path, exc)
