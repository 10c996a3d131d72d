"""`tricopter-gcs origin`: set the EKF origin of a vehicle without GPS (SET_GPS_GLOBAL_ORIGIN).

PX4 boots in Hold, which needs a global position for a multicopter; indoors, with no GPS, EKF2 has one only
once it is given an origin (tricopter_gcs.px4.indoor explains the rest). Needed once per boot.

Send it once EKF2 has settled, not in the first two seconds after boot: PX4 v1.16.0 SITL showed that an
origin arriving inside EKF2's first 0.2 s of fake-position fusion leaves a 14 m horizontal uncertainty that
keeps the pre-arm checks failing until a reboot (``link.commands.wait_position_settled``; `sitl up` waits).
"""
from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from tricopter_gcs.cli.main import add_json_option, emit_json
from tricopter_gcs.errors import InputError, LinkError
from tricopter_gcs.link.commands import DEFAULT_ORIGIN

DEFAULT_LAT, DEFAULT_LON, DEFAULT_ALT_M = DEFAULT_ORIGIN  # the paper's lab (the bridge's Earth field)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("origin", help="set the EKF origin of a vehicle without GPS (once per boot)",
                              description=__doc__.splitlines()[0])
    from tricopter_gcs.cli.urls import add_url_options
    from tricopter_gcs.link.url import DEFAULT_URL

    add_url_options(p, DEFAULT_URL, forward=True)
    p.add_argument("--lat-deg", type=float, default=DEFAULT_LAT, help=f"latitude (default {DEFAULT_LAT})")
    p.add_argument("--lon-deg", type=float, default=DEFAULT_LON, help=f"longitude (default {DEFAULT_LON})")
    p.add_argument("--alt-m", type=float, default=DEFAULT_ALT_M, help=f"altitude AMSL in m (default {DEFAULT_ALT_M})")
    p.add_argument("--timeout-s", type=float, default=30.0, help="vehicle time to wait for the confirmation")
    add_json_option(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tricopter_gcs.link.commands import set_global_origin
    from tricopter_gcs.cli.urls import open_vehicle, resolve_url

    if not (math.isfinite(args.lat_deg) and -90 <= args.lat_deg <= 90):
        raise InputError(f"--lat-deg {args.lat_deg}: expected -90..90")
    if not (math.isfinite(args.lon_deg) and -180 <= args.lon_deg <= 180):
        raise InputError(f"--lon-deg {args.lon_deg}: expected -180..180")
    if not math.isfinite(args.alt_m):
        raise InputError(f"--alt-m {args.alt_m}: expected a finite number")
    with open_vehicle(resolve_url(args), forwards=args.forward) as link:
        ok = set_global_origin(link, args.lat_deg, args.lon_deg, args.alt_m, timeout_s=args.timeout_s)
        sysid = link.target_system
    if not ok:
        raise LinkError(f"vehicle {sysid} did not confirm the origin (no GPS_GLOBAL_ORIGIN) within "
                        f"{args.timeout_s:g} s of its time")
    if args.json:
        emit_json({"command": "origin", "vehicle": sysid, "lat_deg": args.lat_deg, "lon_deg": args.lon_deg,
                   "alt_m": args.alt_m, "confirmed": True})
    else:
        sys.stdout.write(f"vehicle {sysid}: EKF origin set to {args.lat_deg:.7f}, {args.lon_deg:.7f}, "
                         f"{args.alt_m:g} m (confirmed)\n")
    return 0
