"""Time-response metrics (pure numpy)."""
from __future__ import annotations

import math

import numpy as np

__all__ = ["settling_time", "SETTLE_FRACTION", "ATTITUDE_BAND_RAD"]

#: settling band: +-2 % of the step size (the usual definition)
SETTLE_FRACTION = 0.02
#: settling band for attitude angles, which have no step: +-0.01 rad (0.57 deg) about their final value
ATTITUDE_BAND_RAD = 0.01


def settling_time(t_s: np.ndarray, y: np.ndarray, final: float, band: float) -> float:
    """First time after which ``|y - final| <= band`` holds for the rest of the record; ``nan`` if it never
    settles (still outside the band at the end)."""
    t_s = np.asarray(t_s, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(y)
    if not ok.all():
        return math.nan
    outside = np.abs(y - final) > band
    if outside[-1]:
        return math.nan
    idx = np.nonzero(outside)[0]
    if idx.size == 0:
        return 0.0
    return float(t_s[idx[-1] + 1]) if idx[-1] + 1 < t_s.size else math.nan
