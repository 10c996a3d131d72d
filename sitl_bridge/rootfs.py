"""Where an autopilot's working folder (its rootfs) is when ``--rootfs`` is not given: per user, in the XDG state
folder, ``$XDG_STATE_HOME/tricopter-gcs/<reference|px4>-rootfs/<instance>`` (``~/.local/state`` without it).

A rootfs holds state, not a result the user asked for: the parameters that persist across starts like a
Pixhawk's SD card, the autopilot's flight logs and the bridge's ground truth. So it goes where the XDG base
directory specification puts "state data that should persist between (application) restarts", not into the
folder the command happens to be started from.
"""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ["AUTOPILOTS", "state_home", "default_rootfs"]

#: the autopilots with a default rootfs: the reference vehicle and a real PX4 SITL build
AUTOPILOTS = ("reference", "px4")


def state_home() -> Path:
    """``$XDG_STATE_HOME``, or ``~/.local/state`` when it is unset, empty or relative (the XDG specification
    says a relative path there is invalid and to be ignored)."""
    xdg = os.environ.get("XDG_STATE_HOME", "")
    if xdg and os.path.isabs(xdg):
        return Path(xdg)
    return Path.home() / ".local" / "state"


def default_rootfs(autopilot: str, instance: int) -> Path:
    """The default rootfs of ``autopilot`` ("reference" or "px4") for loop instance ``instance``."""
    if autopilot not in AUTOPILOTS:
        raise ValueError(f"autopilot {autopilot!r}: expected one of {', '.join(AUTOPILOTS)}")
    return state_home() / "tricopter-gcs" / f"{autopilot}-rootfs" / str(int(instance))
