"""One line before the first compilation of the numba kernels, so that a first run does not look hung.

The model, the plant and the analysis are numba kernels cached on disk (``tricopter_gcs.kernel_cache_dir``).
The first command that uses them after an install or an upgrade compiles them: tens of seconds without
output. numba recompiles a kernel when its source file changes, so a command's kernels count as compiled
when a marker file named after the command and a fingerprint of the kernel sources (path, size, mtime of
the files that define kernels) exists in the cache folder, as numba keys its cache on each kernel's source
file; the marker is written after the command has run to the end.
"""
from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path
from typing import Any

__all__ = ["NOTICES", "notice_for", "before", "after"]

#: command -> what it compiles and roughly how long that takes once (idle 2-core machine; longer when busy)
NOTICES = {
    "generate": "the model's and PX4 allocation's kernels once (~40 s)",
    "simulate": "the model's kernels once (~40 s)",
    "tune": "the model's kernels once (~40 s)",
    "report": "the analysis kernels once (~10 s)",
    "sitl": "the plant's kernels once (~40 s)",
}

#: the packages whose numba kernels the commands use
_KERNEL_ROOTS = ("tricopter_gcs", "sitl_bridge")


def _fingerprint() -> str:
    h = hashlib.sha256()
    import importlib.util

    for pkg in _KERNEL_ROOTS:
        spec = importlib.util.find_spec(pkg)
        if spec is None or not spec.submodule_search_locations:
            continue
        for root in spec.submodule_search_locations:
            for p in sorted(Path(root).rglob("*.py")):
                try:
                    if "njit" not in p.read_text(encoding="utf-8", errors="replace"):
                        continue  # no kernel here: numba's cache does not depend on it
                    st = p.stat()
                except OSError:
                    continue
                h.update(f"{p}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:16]


def _marker(command: str) -> Path:
    from tricopter_gcs import kernel_cache_dir

    return Path(os.environ.get("NUMBA_CACHE_DIR") or kernel_cache_dir()) / f"compiled-{command}-{_fingerprint()}"


def notice_for(command: str | None) -> str | None:
    """The notice line for ``command`` when its kernels have not been compiled yet, else None."""
    what = NOTICES.get(command or "")
    if what is None or os.environ.get("NUMBA_DISABLE_JIT") == "1":
        return None
    try:
        if _marker(command).exists():
            return None
    except OSError:
        return None
    return f"compiling {what}; later runs reuse them...\n"


#: set in the environment of a child process whose parent has said it already (sitl up's bridge)
QUIET_ENV = "TRICOPTER_GCS_KERNEL_NOTICE_SAID"


def _command(args: Any) -> str | None:
    c = getattr(args, "command", None)
    if c == "sitl" and getattr(args, "sitl_command", None) not in ("bridge", "vehicle", "up"):
        return None
    return c


def before(args: Any) -> None:
    if os.environ.get(QUIET_ENV):
        return
    line = notice_for(_command(args))
    if line:
        sys.stderr.write(line)
        sys.stderr.flush()


def after(args: Any, rc: int) -> None:
    command = _command(args)
    if rc != 0 or command not in NOTICES:
        return
    try:
        m = _marker(command)
        m.parent.mkdir(parents=True, exist_ok=True)
        m.touch()
    except OSError:
        pass  # a read-only cache folder: the notice comes again, nothing else changes
