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
