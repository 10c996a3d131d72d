"""What the hover test asks of a slow link, and how long it waits on one (pure: no I/O).

A telemetry radio at 57600 baud carries 5760 bytes/s (8N1: ten bits a byte), and PX4 gives its MAVLink
instance half of a serial port's bytes by default (v1.16.0: "data rate: 2880 B/s ... @ 57600B"). The hover
test's own streams at their full rates take about 7.3 kB/s: over a radio PX4 would thin every stream at
random. :func:`stream_rates` asks for the messages the test needs at rates that fit a budget of the link's
bytes, keeping each above the rate at which it is still useful, and :class:`Arrivals` measures the period at
which each message really arrives, so that the gates wait for a few of them instead of a fixed second.
"""
from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["QUIET_ON_SLOW_LINKS", "STREAMS", "TELEMETRY_SHARE", "stream_rates", "stream_bytes_per_s", "Arrivals",
           "GATE_MESSAGES", "SENSOR_TIMEOUT_PERIODS", "link_sensor_timeout_s"]

#: name -> (message id, full rate Hz, lowest useful rate Hz, bytes on the wire: MAVLink 2 header + CRC 12
#: + the payload with its extensions, the most a frame of it takes)
STREAMS: dict[str, tuple[int, float, float, int]] = {
    "LOCAL_POSITION_NED": (32, 50.0, 10.0, 12 + 28),
    "ATTITUDE": (30, 50.0, 10.0, 12 + 28),
    "OPTICAL_FLOW_RAD": (106, 20.0, 5.0, 12 + 44),
    "DISTANCE_SENSOR": (132, 20.0, 5.0, 12 + 39),
    "SERVO_OUTPUT_RAW": (36, 20.0, 2.0, 12 + 37),
    "ESTIMATOR_STATUS": (230, 2.0, 1.0, 12 + 42),
    "BATTERY_STATUS": (147, 1.0, 0.5, 12 + 54),
    "EXTENDED_SYS_STATE": (245, 2.0, 1.0, 12 + 2),
    # battery and sensor health for the gates: PX4's Config mode on a serial port sent it less often than
    # twice in 20 s (measured, 921600 baud)
    "SYS_STATUS": (1, 2.0, 1.0, 12 + 43),
}
#: message ids PX4 streams on its own on a serial instance (Config mode, v1.16) that the hover test does not
#: read: on a link too slow for the full rates they are turned off (interval -1). Measured at 57600 with them
#: on: PX4 thinned every stream alike to fit its 2880 B/s, range and flow came at 0.75 Hz instead of the 6.8 Hz
#: asked for, and the envelope's 0.5 s sensor timeout aborted the hold. HOME_POSITION, TIMESYNC, PING,
#: HEARTBEAT stay (MAVSDK uses them).
QUIET_ON_SLOW_LINKS = (
    24, 26, 29, 31, 33, 62, 65, 69, 74, 83, 85, 87, 105, 116, 124, 129, 137, 141, 143, 225, 231, 241, 246, 250,
    251, 254, 285, 290, 291, 331, 340)

#: the share of the link's bytes the requested streams may take: PX4 keeps half of a serial port for itself
#: (its other streams, parameters, commands) and the set-points and heartbeats go the other way
TELEMETRY_SHARE = 0.4

#: the messages the gates judge, each needed at least twice (a period measured) before they are judged
GATE_MESSAGES = ("HEARTBEAT", "SYS_STATUS", "OPTICAL_FLOW_RAD", "DISTANCE_SENSOR", "LOCAL_POSITION_NED")


#: periods of the slowest sensor stream the envelope waits before it calls flow, range or position lost
SENSOR_TIMEOUT_PERIODS = 3.0
#: the streams whose silence the envelope judges (flight/envelope.py: flow_lost, range_lost, position_invalid)
SENSOR_STREAMS = ("OPTICAL_FLOW_RAD", "DISTANCE_SENSOR", "LOCAL_POSITION_NED")


def link_sensor_timeout_s(plan_timeout_s: float, baud: int | None) -> float:
    """The envelope's sensor timeout on a link of ``baud``: the plan's, or :data:`SENSOR_TIMEOUT_PERIODS`
    periods of the slowest sensor stream :func:`stream_rates` asks for there when that is longer (so that a
    stream thinned to fit a radio is not called lost between two of its messages: at 19200 baud flow comes
    every 0.41 s, and a 0.5 s timeout would abort on one late message)."""
    rates = stream_rates(baud)
    return max(plan_timeout_s, SENSOR_TIMEOUT_PERIODS / min(rates[n] for n in SENSOR_STREAMS))


def stream_bytes_per_s(rates: dict[str, float]) -> float:
    return sum(hz * STREAMS[n][3] for n, hz in rates.items())


def stream_rates(baud: int | None) -> dict[str, float]:
    """Rate in Hz to ask for each of :data:`STREAMS` on a link of ``baud`` (None: a network link, full rates).

    All streams are scaled by one factor so their bytes fit ``TELEMETRY_SHARE`` of ``baud / 10`` bytes/s,
    but none below its lowest useful rate, the rest taking up what the floors cost; on a link too slow even
    for the floors every stream runs at its floor scaled down alike."""
    full = {n: s[1] for n, s in STREAMS.items()}
    if baud is None:
        return full
    budget = TELEMETRY_SHARE * baud / 10.0
    if stream_bytes_per_s(full) <= budget:
        return full
    floors = {n: s[2] for n, s in STREAMS.items()}
    floor_cost = stream_bytes_per_s(floors)
    if floor_cost >= budget:
        k = budget / floor_cost
        return {n: hz * k for n, hz in floors.items()}
    # one factor k on the part above the floors: sum(floor + k (full - floor)) * size = budget
    extra = stream_bytes_per_s(full) - floor_cost
    k = (budget - floor_cost) / extra
    return {n: floors[n] + k * (full[n] - floors[n]) for n in STREAMS}


@dataclass
class Arrivals:
    """Autopilot times at which each message arrived (the last few), to measure its period."""

    keep: int = 8
    times: dict[str, list[float]] = field(default_factory=dict)

    def add(self, name: str, t_s: float) -> None:
        ts = self.times.setdefault(name, [])
        if not ts or t_s > ts[-1]:
            ts.append(t_s)
            del ts[:-self.keep]

    def count(self, name: str) -> int:
        return len(self.times.get(name, ()))

    def period_s(self, name: str) -> float | None:
        """Mean interval of the kept arrivals, None with fewer than two."""
        ts = self.times.get(name, ())
        return (ts[-1] - ts[0]) / (len(ts) - 1) if len(ts) >= 2 else None

    def window_s(self, name: str, minimum_s: float, periods: float = 3.0) -> float:
        """How old the newest ``name`` may be and still count as arriving: ``periods`` of its measured period,
        at least ``minimum_s`` (the plan's window)."""
        p = self.period_s(name)
        return minimum_s if p is None else max(minimum_s, periods * p)

    def missing(self, names: tuple[str, ...] = GATE_MESSAGES, n: int = 2) -> list[str]:
        """The names of ``names`` heard fewer than ``n`` times."""
        return [x for x in names if self.count(x) < n]
