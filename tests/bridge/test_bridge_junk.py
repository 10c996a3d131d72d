"""The bridge survives junk and counts it (issue 27): a client that sends only junk (random bytes, truncated,
oversized and wrong-length MAVLink 2 frames) over the simulator TCP port, then a PX4 stand-in that flies a
lockstep session; the bridge's bad-frames figure covers the junk session too."""
from __future__ import annotations

import random
import socket
import time

from harness.bridge_standin import Px4StandIn, running_bridge
from harness.junk import junk_datagrams


def test_junk_session_then_px4_session_bad_frames_counted(paper_vehicle):
    with running_bridge(paper_vehicle) as (bridge, h):
        rng = random.Random(5)
        s = socket.create_connection(("127.0.0.1", h.port), timeout=5)
        try:
            t_end = time.monotonic() + 3.0
            while time.monotonic() < t_end:
                for d in junk_datagrams(rng):
                    s.sendall(d)
                time.sleep(0.002)
        finally:
            s.close()
        deadline = time.monotonic() + 5
        while bridge.stats().connected and time.monotonic() < deadline:
            time.sleep(0.02)
        junk_bad = bridge.stats().bad_frames
        assert junk_bad > 0
        px4 = Px4StandIn(h.port).connect()
        try:
            rx = px4.run(until_sim_s=0.3)  # lockstep works after the junk
        finally:
            px4.close()
        st = bridge.stats()
    assert st.sessions == 2 and len(rx.sensors) > 10
    assert st.bad_frames >= junk_bad  # the PX4 session did not reset the figure
