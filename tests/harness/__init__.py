"""Test harness shared by every test that starts a loop: free instances and ports, processes, paths.

Modules: :mod:`harness.paths` (REPO, DATA, GENERATED_PARAMS, PX4_DIR, CLI, env), :mod:`harness.instances`
(free loop instances), :mod:`harness.process` (start, wait for ready, stop), and the loops:
:mod:`harness.hover_harness` (`sitl up` / `sitl bridge` + `sitl vehicle` for hover-test, real PX4 too),
:mod:`harness.px4_harness` (`sitl up` for either autopilot and a scripted pilot), :mod:`harness.vehicle_loop`
(in-process bridge + `sitl vehicle`), :mod:`harness.report_flight` (a flight that returns its ULog),
:mod:`harness.bridge_standin` (PX4's simulator side), :mod:`harness.param_vehicle` (a parameter vehicle),
:mod:`harness.udp_ports` (a free UDP port)."""
from harness.paths import CLI, DATA, GENERATED_PARAMS, PX4_DIR, REPO, SHARED_DATA, ULOG

__all__ = ["CLI", "DATA", "GENERATED_PARAMS", "PX4_DIR", "REPO", "SHARED_DATA", "ULOG"]
