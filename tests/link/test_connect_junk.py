"""Connecting survives junk (issue 27): random bytes, truncated, oversized and wrong-length MAVLink 2 frames
arriving at the ground-station port (real UDP on loopback) neither eat the vehicle's heartbeat nor stop the
connect, and the link counts what it drops."""
from __future__ import annotations

import random
import socket
import time

from harness.junk import JunkSender, junk_datagrams
from harness.param_vehicle import vehicle
from tricopter_gcs.link.codec import MavCodec
from tricopter_gcs.link.connection import open_link

HB = MavCodec(1, 1).encode("HEARTBEAT", type=2, autopilot=12, base_mode=29, custom_mode=0, system_status=3,
                           mavlink_version=3)


def test_a_junk_datagram_never_swallows_the_next_one():
    c, rng = MavCodec(), random.Random(7)
    for _ in range(50):
        for d in junk_datagrams(rng):
            bad = c.bad_frames
            assert all(m.get_srcSystem() != 1 or m.get_type() == "HEARTBEAT" for m in c.parse(d, datagram=True))
            assert c.bad_frames > bad or d.startswith(HB[:1]) and len(d) > len(HB)  # every kind is counted...
            assert [m.get_type() for m in c.parse(HB, datagram=True)] == ["HEARTBEAT"]  # ...and forgotten


MARKED = MavCodec(1, 1).encode("HEARTBEAT", type=2, autopilot=12, base_mode=29, custom_mode=777, system_status=3,
                               mavlink_version=3)


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_20_connects_with_3_s_of_junk_at_the_ground_station_port_none_fails():
    failures, bad = [], []
    for i in range(20):
        port = _free_port()
        # the junk starts first and goes on for 3 s; the vehicle (1 Hz heartbeats, like PX4) starts 0.3 s in; the
        # connect has 2.5 s: a junk datagram that swallowed the next one would lose a heartbeat in two
        with JunkSender(port, duration_s=3.0, rate_hz=3000, seed=i) as junk:
            link = None
            try:
                time.sleep(0.3)
                with vehicle(gcs_port=port, heartbeat_period_s=1.0):
                    # bind now: junk and heartbeats arrive from here on
                    link = open_link(f"udpin:127.0.0.1:{port}", heartbeat_timeout_s=2.5)
                    t_end = time.monotonic() + 0.5
                    while time.monotonic() < t_end:  # keep reading under junk: it is counted
                        link.recv(timeout_s=0.05)
                    bad.append(link.codec.bad_frames)
            except Exception as exc:  # noqa: BLE001 - every failure is collected and reported below
                failures.append((i, str(exc)))
            finally:
                if link is not None:
                    link.close()
        assert junk.sent > 0
    assert failures == []
    assert min(bad) > 0, bad


def test_link_over_udp_gets_every_heartbeat_that_follows_a_junk_datagram():
    port = _free_port()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rng = random.Random(3)
    with vehicle(gcs_port=port, heartbeat_period_s=1.0):
        link = open_link(f"udpin:127.0.0.1:{port}", heartbeat_timeout_s=5.0)
        try:
            sent = 0
            for _ in range(20):
                for d in junk_datagrams(rng):
                    tx.sendto(d, ("127.0.0.1", port))
                    tx.sendto(MARKED, ("127.0.0.1", port))  # a heartbeat from system 1 right after it
                    sent += 1
            got, t_end = 0, time.monotonic() + 2.0
            while time.monotonic() < t_end and got < sent:
                m = link.recv(types=("HEARTBEAT",), timeout_s=0.1)
                got += m is not None and m.custom_mode == 777
            assert got == sent and link.codec.bad_frames > 0
        finally:
            link.close()
            tx.close()
