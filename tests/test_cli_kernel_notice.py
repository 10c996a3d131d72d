"""The one-line notice when a command compiles numba kernels: exactly when numba compiles (a cache miss),
once per process, and not when the kernels come from the cache. A tiny kernel with ``cache=True`` in a
temporary module stands for the toolkit's, compiled in a fresh process with a fresh cache folder and then
loaded from that cache by a second process."""
from __future__ import annotations

import argparse
import subprocess
import sys

from harness.paths import env
from tricopter_gcs.cli import kernels

SCRIPT = """
import argparse, sys
sys.path.insert(0, {folder!r})
from tricopter_gcs.cli import kernels
kernels.before(argparse.Namespace(command={command!r}))
import tinykernel
assert tinykernel.double(2.0) == 4.0 and tinykernel.triple(2.0) == 6.0
kernels.after()
import numba
numba.njit(lambda x: x + 1)(1)  # after the command: no listener, no line
print("done")
"""

KERNELS = """
from numba import njit

@njit(cache=True)
def double(x):
    return 2.0 * x

@njit(cache=True)
def triple(x):
    return 3.0 * x
"""


def _run(tmp_path, command: str):
    e = env()
    e["NUMBA_CACHE_DIR"] = str(tmp_path / "cache")
    return subprocess.run([sys.executable, "-c", SCRIPT.format(folder=str(tmp_path), command=command)], env=e,
                          capture_output=True, text=True, timeout=300)


def test_notice_when_compiling_once_and_not_from_the_cache(tmp_path):
    (tmp_path / "tinykernel.py").write_text(KERNELS)
    first = _run(tmp_path, "generate")
    assert first.returncode == 0, first.stderr
    # two kernels compiled, one line
    assert first.stderr == "compiling the model's and PX4 allocation's kernels once (~40 s); later runs reuse them...\n"
    second = _run(tmp_path, "generate")  # the same kernels, now from the cache: silent
    assert second.returncode == 0 and second.stderr == "" and second.stdout == "done\n"
    (tmp_path / "tinykernel.py").write_text(KERNELS.replace("2.0 * x", "x + x"))  # a changed source recompiles
    assert _run(tmp_path, "report").stderr == "compiling the analysis kernels once (~10 s); later runs reuse them...\n"


def test_commands_without_kernels_listen_for_nothing():
    for ns in (argparse.Namespace(command="params"), argparse.Namespace(command="sitl", sitl_command="fault")):
        kernels.before(ns)
        assert kernels._active == []
    kernels.before(argparse.Namespace(command="sitl", sitl_command="bridge"))
    assert len(kernels._active) == 1
    kernels.after()
    assert kernels._active == []
