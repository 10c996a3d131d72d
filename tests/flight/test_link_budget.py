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


@pytest.mark.parametrize("baud", [None, 921600, 115200, 57600])
def test_the_plans_sensor_timeout_stands_where_the_link_carries_the_sensors_often_enough(baud):
    from tricopter_gcs.flight.link_budget import SENSOR_STREAMS, link_sensor_timeout_s

    r = stream_rates(baud)
    assert 3.0 / min(r[n] for n in SENSOR_STREAMS) < 0.5  # 57600: flow and range at 6.84 Hz, 0.44 s
    assert link_sensor_timeout_s(0.5, baud) == 0.5


@pytest.mark.parametrize("baud", [38400, 19200, 9600])
def test_a_slower_link_waits_three_periods_of_its_slowest_sensor_stream(baud):
    from tricopter_gcs.flight.link_budget import link_sensor_timeout_s

    r = stream_rates(baud)
    slowest = min(r["OPTICAL_FLOW_RAD"], r["DISTANCE_SENSOR"], r["LOCAL_POSITION_NED"])
    assert slowest == r["OPTICAL_FLOW_RAD"] < 6.0
    assert link_sensor_timeout_s(0.5, baud) == pytest.approx(3.0 / slowest, rel=1e-12)
    assert link_sensor_timeout_s(0.5, baud) > 0.5
    assert link_sensor_timeout_s(10.0, baud) == 10.0  # a plan's longer timeout is kept


def test_at_the_boundary_the_longer_of_the_two_is_taken():
    from tricopter_gcs.flight.link_budget import link_sensor_timeout_s

    # the baud at which flow comes at exactly 6 Hz, 3 periods = 0.5 s: just above it the plan's 0.5 s stands
    lo, hi = 38400, 57600
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if stream_rates(mid)["OPTICAL_FLOW_RAD"] < 6.0 else (lo, mid)
    assert link_sensor_timeout_s(0.5, hi * 1.001) == 0.5
    assert link_sensor_timeout_s(0.5, lo * 0.999) > 0.5


def test_the_hover_test_flies_a_slow_link_with_the_links_timeout_and_a_fast_one_with_the_plans():
    from tricopter_gcs.flight.link_budget import link_sensor_timeout_s
    from tricopter_gcs.flight.plan import load_plan
    from tricopter_gcs.flight.run_types import RunOptions
    from tricopter_gcs.flight.runner import HoverTest

    plan = load_plan("paper")
    assert plan.envelope.sensor_timeout_s == 0.5
    slow = HoverTest(plan, RunOptions(mavsdk_url="udpin://127.0.0.1:1", link_baud=19200))
    assert slow.plan.envelope.sensor_timeout_s == link_sensor_timeout_s(0.5, 19200) > 1.0
    assert slow.flight.plan is slow.plan  # the flight's checks use the same envelope
    fast = HoverTest(plan, RunOptions(mavsdk_url="udpin://127.0.0.1:1", link_baud=None))
    assert fast.plan is plan
