"""Where things are, for every test and harness module: one definition instead of one per file."""
from __future__ import annotations

import atexit
import functools
import os
import shutil
import sys
import tempfile
from pathlib import Path

#: the repository (the worktree the tests run from)
REPO = Path(__file__).resolve().parents[2]
TESTS = REPO / "tests"
#: tests/data: small vehicle, gain and plan files of the tests
DATA = TESTS / "data"
#: the generated PX4 parameter file (the tuned gains), as committed by `scripts/regen_all.sh`
GENERATED_PARAMS = REPO / "px4_params" / "abara-single-tilt-tricopter-tuned.params"
#: real PX4 logs and PX4 SITL beside the repository in the workplace (never copied)
SHARED = (REPO.parent / "shared").resolve()
SHARED_DATA = SHARED / "data"
ULOG = SHARED_DATA / "ulog"
PX4_DIR = Path(os.environ.get("PX4_SITL_DIR") or SHARED / "px4-sitl" / "v1.16.0")
#: the toolkit's command line as a subprocess
CLI = [sys.executable, "-m", "tricopter_gcs.cli"]


@functools.cache
def state_home() -> Path:
    """The XDG state folder of the subprocesses the tests start: a temporary folder of this test process
    (removed at its exit), so that a command left to its default rootfs (``sitl up`` in the README's quick
    start) writes there, not into the user's ~/.local/state."""
    d = Path(tempfile.mkdtemp(prefix="tricopter-gcs-test-state-"))
    atexit.register(shutil.rmtree, d, ignore_errors=True)
    return d


def env() -> dict[str, str]:
    """The environment of a subprocess: this repository first on PYTHONPATH, so that a subprocess runs the
    code under test, not whatever tricopter_gcs the venv's editable install points at; XDG_STATE_HOME in
    :func:`state_home`."""
    e = dict(os.environ)
    e["PYTHONPATH"] = str(REPO) + os.pathsep + e.get("PYTHONPATH", "")
    e["XDG_STATE_HOME"] = str(state_home())
    return e
