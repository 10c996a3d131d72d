"""Issue 14: compiled numba kernels never go into the installed package. A command-line subprocess with
no NUMBA_CACHE_DIR of its own compiles its kernels into the per-user cache folder, and the package's folders
receive no file; an explicit NUMBA_CACHE_DIR is respected. (.ci/run checks the same on a non-editable
install after the README's first command.)"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import sitl_bridge
import tricopter_gcs

PACKAGE_DIRS = [Path(tricopter_gcs.__file__).parent, Path(sitl_bridge.__file__).parent]


def _files_newer_than(dirs: list[Path], t0: float) -> list[Path]:
    out = []
    for d in dirs:
        for p in d.rglob("*"):
            if p.is_file() and p.suffix != ".pyc" and p.stat().st_mtime >= t0:
                out.append(p)
    return out


def _run_cli(tmp_path: Path, env_extra: dict[str, str]) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    env.update(HOME=str(tmp_path / "home"), **env_extra)
    return subprocess.run(
        [sys.executable, "-m", "tricopter_gcs.cli", "simulate", "--duration", "1", "--compare", "none",
         "--no-figures", "--out", str(tmp_path / "out")],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)


def test_cli_subprocess_caches_kernels_in_the_user_cache_not_the_package(tmp_path):
    t0 = time.time() - 1.0
    r = _run_cli(tmp_path, {})
    assert r.returncode == 0, r.stderr
    cache = tmp_path / "home" / ".cache" / "tricopter-gcs"
    cached = [p for p in cache.rglob("*") if p.suffix in (".nbi", ".nbc")]
    assert len(cached) >= 4, f"no compiled kernels cached under {cache}: {sorted(cache.rglob('*'))[:5]}"
    assert _files_newer_than(PACKAGE_DIRS, t0) == []


def test_user_numba_cache_dir_is_respected(monkeypatch, tmp_path):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert tricopter_gcs.kernel_cache_dir() == str(tmp_path / "mine")


def test_kernel_cache_dir_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    if sys.platform.startswith("linux"):
        assert tricopter_gcs.kernel_cache_dir().startswith(str(tmp_path / "tricopter-gcs" / "numba-py"))
