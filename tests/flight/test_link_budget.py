"""What the hover test asks of a slow link (flight/link_budget.py): stream rates from the baud rate, and the
gates' freshness windows from the periods the messages really arrive at."""
from __future__ import annotations

import pytest

from tricopter_gcs.flight.link_budget import (QUIET_ON_SLOW_LINKS, STREAMS, TELEMETRY_SHARE, Arrivals, stream_bytes_per_s,
                                              stream_rates)

FULL = {n: s[1] for n, s in STREAMS.items()}


@pytest.mark.parametrize("baud", [None, 921600, 460800])
def test_fast_links_get_the_full_rates(baud):
    assert stream_rates(baud) == FULL


@pytest.mark.parametrize("baud", [57600, 76800, 115200])
def test_a_radio_gets_rates_that_fit_its_share_and_stay_useful(baud):
    r = stream_rates(baud)
    assert stream_bytes_per_s(r) == pytest.approx(TELEMETRY_SHARE * baud / 10, rel=1e-9)
    for n, (_mid, full, floor, _size) in STREAMS.items():
        assert floor <= r[n] <= full, n
    # one factor above the floors: position and flow thinned alike
    k = [(r[n] - STREAMS[n][2]) / (STREAMS[n][1] - STREAMS[n][2]) for n in STREAMS]
    assert max(k) - min(k) < 1e-9


def test_57600_figures():
    r = stream_rates(57600)
    assert stream_bytes_per_s(FULL) > 7400   # the full rates take more than the whole radio
    assert 14.5 < r["LOCAL_POSITION_NED"] < 15.5 and 6.5 < r["OPTICAL_FLOW_RAD"] < 7.0


def test_a_link_slower_than_the_floors_scales_the_floors():
    r = stream_rates(9600)
    assert stream_bytes_per_s(r) == pytest.approx(TELEMETRY_SHARE * 960, rel=1e-9)
    assert r["LOCAL_POSITION_NED"] / r["OPTICAL_FLOW_RAD"] == pytest.approx(10.0 / 5.0, rel=1e-9)


def test_arrivals_measure_periods_and_windows():
    a = Arrivals(keep=4)
    assert a.period_s("OPTICAL_FLOW_RAD") is None
    assert a.window_s("OPTICAL_FLOW_RAD", 1.0) == 1.0
    for t in (10.0, 11.5, 13.0, 14.5, 16.0):
        a.add("OPTICAL_FLOW_RAD", t)
    a.add("OPTICAL_FLOW_RAD", 15.0)   # older than the newest: ignored
    assert a.count("OPTICAL_FLOW_RAD") == 4
    assert a.period_s("OPTICAL_FLOW_RAD") == pytest.approx(1.5)
    assert a.window_s("OPTICAL_FLOW_RAD", 1.0) == pytest.approx(4.5)   # three periods of a slow link
    for t in (1.0, 1.02, 1.04):
        a.add("DISTANCE_SENSOR", t)
    assert a.window_s("DISTANCE_SENSOR", 1.0) == 1.0                  # never below the plan's window
    assert a.missing(("OPTICAL_FLOW_RAD", "DISTANCE_SENSOR", "SYS_STATUS")) == ["SYS_STATUS"]


def test_the_streams_turned_off_on_a_slow_link_are_none_the_test_or_mavsdk_reads():
    read = {s[0] for s in STREAMS.values()} | {0, 4, 111, 242, 253}   # + HEARTBEAT, PING, TIMESYNC, HOME, STATUSTEXT
    assert not read & set(QUIET_ON_SLOW_LINKS)
    assert len(set(QUIET_ON_SLOW_LINKS)) == len(QUIET_ON_SLOW_LINKS)
