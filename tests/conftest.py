"""Shared fixtures. Real PX4 data is read from ../shared/data (never copied); tests skip without it.

This folder is on sys.path (rootdir conftest, prepend import mode, no ``__init__.py`` in the test folders), so
the harness package imports as ``harness`` from every test folder."""
from __future__ import annotations

from pathlib import Path

import pytest

from harness.paths import GENERATED_PARAMS, REPO, SHARED_DATA


@pytest.fixture(scope="session")
def repo() -> Path:
    """The repository the tests run from."""
    return REPO


@pytest.fixture(scope="session")
def generated_params() -> Path:
    """The committed generated PX4 parameter file (tuned gains)."""
    return GENERATED_PARAMS


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real PX4 data folder {SHARED_DATA} is absent (it sits beside the repository in the workplace)")
    return SHARED_DATA


@pytest.fixture(scope="session")
def paper_vehicle():
    from tricopter_gcs.io import load_vehicle

    return load_vehicle()


@pytest.fixture(scope="session")
def paper_gains():
    from tricopter_gcs.io import load_gains

    return load_gains("paper")


# ----------------------------------------------------------------------------- no process outlives its module
# Measured in a loaded full run: two `sitl up` processes whose test had given up on them (communicate timed out
# after SIGINT) ran on for 30 minutes with their bridges, taking a third of the machine from every later test.
# pytest becomes the subreaper of everything the tests start (Linux), so orphans (a bridge whose `sitl up` was
# killed, PX4 whose loop died) stay its descendants; after each module whatever is still alive is stopped
# (SIGTERM, then SIGKILL after 5 s) and named on stderr.
def _become_subreaper() -> bool:
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        return ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0) == 0  # PR_SET_CHILD_SUBREAPER
    except (OSError, AttributeError):
        return False


_SUBREAPER = _become_subreaper()


def _descendants(root: int) -> list[tuple[int, str]]:
    kids: dict[int, list[int]] = {}
    names: dict[int, str] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
        except OSError:
            continue
        rest = stat[stat.rindex(")") + 2:].split()
        if rest[0] == "Z":
            continue
        kids.setdefault(int(rest[1]), []).append(int(d.name))
        names[int(d.name)] = cmd[:160]
    out, todo = [], [root]
    while todo:
        for c in kids.get(todo.pop(), []):
            out.append((c, names.get(c, "?")))
            todo.append(c)
    return out


def _reap() -> None:
    import os

    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return


@pytest.fixture(scope="module", autouse=True)
def _no_leftover_processes(request):
    yield
    if not _SUBREAPER:
        return
    import os
    import signal
    import sys
    import time

    left = _descendants(os.getpid())
    if not left:
        return
    sys.stderr.write(f"\n{request.node.name}: {len(left)} process(es) outlived their test, stopping them: "
                     + "; ".join(f"{p} {c}" for p, c in left) + "\n")
    for sig, wait_s in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 2.0)):
        for p, _ in left:
            try:
                os.kill(p, sig)
            except ProcessLookupError:
                pass
        end = time.monotonic() + wait_s
        while time.monotonic() < end and _descendants(os.getpid()):
            _reap()
            time.sleep(0.1)
        left = _descendants(os.getpid())
        if not left:
            break
    _reap()


# ----------------------------------------------------------------------------- free loop instances
@pytest.fixture
def loop_instance():
    """A free loop instance (ports locked against every other test process; see harness.instances)."""
    from harness.instances import instance

    with instance() as n:
        yield n


@pytest.fixture(scope="module")
def module_instance():
    """A free loop instance held for a whole module (module-scoped loops)."""
    from harness.instances import instance

    with instance() as n:
        yield n


# ----------------------------------------------------------------------------- markers: the loop and PX4 tiers
# loop: the test starts a loop (bridge + reference vehicle, `sitl up`, or real PX4). A test is one when
#   (1) it sits in tests/loop/, (2) it takes a loop instance (fixtures loop_instance, module_instance), or
#   (3) its module imports a loop harness (harness.hover_harness, px4_harness, vehicle_loop, report_flight).
#   A test that takes an instance without being marked fails (_loop_marker_guard below), so the rule cannot
#   silently miss one. `python -m pytest -m "not loop"` is the fast tier.
# px4: needs real PX4 SITL (marked explicitly in the module, pytestmark); every px4 test is a loop test.
# xdist: each px4 module is one xdist_group, so that real PX4 runs in several lanes at once (PX4 SITL at real
#   time needs little CPU: the wall time is the flights'); a module with a module-scoped fixture of its own
#   (a loop or a flight shared by its tests) is one group too, so that the fixture runs once, not once per
#   worker. `--dist loadgroup` (pyproject).
# long: tests beyond CI's 10-minute budget on 2 cores (docs/testing.md, "Tiers"), deselected by the README's
#   command (addopts `-m "not long"`) and run with `python -m pytest -m long` (or `-m ""` for everything).
#   Each covers a case a shorter test of the default tier also covers in part (the same gate, abort, link or
#   PX4 path): longer plans, more fault kinds, slower links, more repetitions, the cluster.
#   tests/test_architecture.py fails when an entry names no test, so the list cannot rot.
LONG = (
    # real PX4: the longer plan, more faults
    "tests/flight/test_hover_px4.py::test_paper_plan_on_real_px4",  # its assertions are the journey's, twice
    "tests/flight/test_hover_px4.py::test_acceptance_plan_on_real_px4",
    "tests/flight/test_hover_px4.py::test_fault_on_real_px4",
    "tests/flight/test_hover_px4.py::test_telemetry_loss_on_real_px4",
    # real PX4 over one serial port, both boots (PX4 at real time takes about 40 % of a core while it runs;
    # in the default tier the suite went past CI's budget: docs/testing.md); the router's serial port is tested
    # against the reference vehicle in the default tier
    "tests/link/test_serial_px4.py",
    # real PX4 against the reference vehicle, flown on both (the default tier flies each on its own); the
    # outputs' push on real PX4 (the generated files' PWM_MAIN_FUNCn = 0 rows are checked by default)
    "tests/loop/test_px4_differential.py",
    "tests/loop/test_px4_outputs_disabled.py",
    # the reference vehicle: the longer plan, more abort kinds (flow dropout and SIGTERM stay in the default
    # tier), more gate refusals
    "tests/flight/test_hover_plans.py::test_acceptance_plan_passes_and_agrees_with_ground_truth",
    "tests/flight/test_hover_aborts.py::test_disarm_abort_lands_above_its_height",
    "tests/flight/test_hover_aborts.py::test_disarm_abort_kills_the_motors_below_its_height",
    "tests/flight/test_hover_aborts.py::test_time_limit_aborts_holds_then_lands",
    "tests/flight/test_hover_aborts.py::test_low_battery_aborts_and_lands",
    "tests/flight/test_hover_aborts.py::test_stuck_tilt_servo_trips_the_yaw_rate_limit",
    "tests/flight/test_hover_aborts.py::test_range_dropout_aborts_and_lands",
    "tests/flight/test_hover_aborts.py::test_motor_failure_aborts_and_lands",
    "tests/flight/test_hover_aborts.py::test_wind_pushes_the_vehicle_out_of_the_box",
    "tests/flight/test_hover_aborts.py::test_telemetry_loss_aborts_and_lands_when_the_link_returns",
    "tests/flight/test_hover_aborts.py::test_link_lost_for_good_exits_5_and_says_so",
    "tests/flight/test_hover_gates.py::test_no_flow_refuses",
    "tests/flight/test_hover_link_none.py::test_link_url_none_skips_the_parameter_gate_and_says_what_the_gates_wait_for",
    # repetitions: 1000 fuzzed logs, 20 connects in junk, slow parameter faults
    "tests/analysis/test_report_robustness.py::test_fuzz_1000_seeded_mutations_no_traceback",
    "tests/link/test_connect_junk.py::test_20_connects_with_3_s_of_junk_at_the_ground_station_port_none_fails",
    "tests/link/test_params_protocol.py::test_vehicle_that_stops_taking_new_parameters_is_rolled_back",
    "tests/link/test_params_cli.py::test_verification_failure_exit_1_and_rolled_back",
    "tests/link/test_cli_params_verbs.py::test_diff_changed_only_lists_what_a_push_would_change",
    "tests/link/test_cli_params_verbs.py::test_set_bad_input_sends_nothing",
    "tests/link/test_push_unknown_names.py::test_only_a_misspelt_name_is_not_nothing_to_do",
    "tests/loop/test_vehicle_up_cli.py::test_generated_px4_configuration_flies_in_the_loop",
    # the Dask cluster (an optional extra), the tuner's reproduction, the kernel cache in a fresh subprocess
    "tests/model/test_cluster_monte_carlo.py",
    "tests/model/test_cluster_seams.py",
    "tests/analysis/test_cluster_report.py::test_batch_report_on_a_local_dask_cluster_equals_the_local_batch",
    "tests/model/test_control_sim.py::test_committed_tuned_gains_are_what_tune_produces",
    "tests/bridge/test_kernel_cache.py::test_cli_subprocess_caches_kernels_in_the_user_cache_not_the_package",
    # --fit-vehicle's identifiability on three reference flights flown at full speed (about 100 s of CPU);
    # the sigma's own tests and the identification plan's checks stay in the default tier
    "tests/analysis/test_identifiability.py",
)




def _is_long(nodeid: str) -> bool:
    return any(nodeid == k or nodeid.startswith(k + "[") or nodeid.startswith(k + "::") for k in LONG)


LOOP_HARNESSES = ("harness.hover_harness", "harness.px4_harness", "harness.vehicle_loop", "harness.report_flight")
INSTANCE_FIXTURES = ("loop_instance", "module_instance")


def _imports_a_loop_harness(module) -> bool:
    import inspect

    for v in vars(module).values():
        name = v.__name__ if inspect.ismodule(v) else getattr(v, "__module__", None)
        if isinstance(name, str) and name.startswith(LOOP_HARNESSES):
            return True
    return False


def _has_own_module_fixture(item) -> bool:
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return False
    for name, defs in info.name2fixturedefs.items():
        for d in defs:
            if d.scope == "module" and (name == "module_instance"
                                        or getattr(d.func, "__module__", None) == item.module.__name__):
                return True
    return False


def pytest_collection_modifyitems(config, items):
    loop_dir = Path(__file__).resolve().parent / "loop"
    harness_modules: dict[str, bool] = {}
    for item in items:
        if _is_long(item.nodeid):
            item.add_marker(pytest.mark.long)
        mod = getattr(item, "module", None)
        if mod is None:
            continue
        if mod.__name__ not in harness_modules:
            harness_modules[mod.__name__] = _imports_a_loop_harness(mod)
        is_px4 = item.get_closest_marker("px4") is not None
        if (is_px4 or loop_dir in Path(str(item.path)).parents or harness_modules[mod.__name__]
                or any(f in item.fixturenames for f in INSTANCE_FIXTURES)):
            item.add_marker(pytest.mark.loop)
        if is_px4:
            # a module may name a parametrized module-scoped fixture (XDIST_GROUP_BY) whose instances are
            # independent boots: one group each, so that they run in parallel lanes
            by = getattr(item.module, "XDIST_GROUP_BY", None)
            param = item.callspec.params[by] if by and hasattr(item, "callspec") and by in item.callspec.params else ""
            item.add_marker(pytest.mark.xdist_group(f"px4:{item.module.__name__}" + (f"[{param}]" if param else "")))
        elif _has_own_module_fixture(item):
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))


@pytest.hookimpl(tryfirst=True)
def pytest_sessionstart(session):
    """The whole suite (no paths given, as the README's command): compile the kernels once in the controller
    before xdist starts its workers (harness/warm.py says why)."""
    config = session.config
    if hasattr(config, "workerinput") or config.args != [] and config.args != config.getini("testpaths"):
        return
    if config.option.collectonly:
        return
    from harness.warm import warm_kernels

    line = warm_kernels()
    tr = config.pluginmanager.get_plugin("terminalreporter")
    if tr is not None:
        tr.write_line(line)


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):  # before the fixtures are set up
    from harness import instances

    item.stash[_TAKEN] = instances.taken


@pytest.hookimpl(trylast=True)
def pytest_runtest_teardown(item):  # after the fixtures are torn down (an error here stops nothing)
    from harness import instances

    before = item.stash.get(_TAKEN, instances.taken)
    if instances.taken > before and item.get_closest_marker("loop") is None:
        raise AssertionError(f"{item.nodeid} took a loop instance but is not marked loop (see conftest's rules)")


_TAKEN = pytest.StashKey[int]()
