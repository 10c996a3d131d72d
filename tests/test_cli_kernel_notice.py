"""The one-line notice before the numba kernels are compiled the first time, and only then."""
from __future__ import annotations

import argparse

from tricopter_gcs.cli import kernels


def test_notice_until_a_command_has_run_once_then_silence(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv(kernels.QUIET_ENV, raising=False)
    gen = argparse.Namespace(command="generate")
    kernels.before(gen)
    assert capsys.readouterr().err == ("compiling the model's and PX4 allocation's kernels once (~40 s); later runs "
                                       "reuse them...\n")
    kernels.after(gen, 2)  # failed before the end: the kernels may not all be compiled, say it again next time
    kernels.before(gen)
    assert capsys.readouterr().err.startswith("compiling ")
    kernels.after(gen, 0)
    kernels.before(gen)
    assert capsys.readouterr().err == ""
    # each command has its own kernels: report's notice still comes
    kernels.before(argparse.Namespace(command="report"))
    assert capsys.readouterr().err == "compiling the analysis kernels once (~10 s); later runs reuse them...\n"
    # commands without kernels say nothing; nor does a child whose parent said it
    kernels.before(argparse.Namespace(command="params"))
    kernels.before(argparse.Namespace(command="sitl", sitl_command="fault"))
    monkeypatch.setenv(kernels.QUIET_ENV, "1")
    kernels.before(argparse.Namespace(command="sitl", sitl_command="bridge"))
    assert capsys.readouterr().err == ""
