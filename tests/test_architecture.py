"""The import rules of pyproject.toml ([tool.importlinter]) hold: run import-linter on the installed tree."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path
from harness.paths import REPO



def test_import_contracts_hold():
    exe = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))
    r = subprocess.run([exe, str(REPO / "pyproject.toml")], cwd=REPO, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "0 broken" in r.stdout, r.stdout


def _hard_dependencies() -> set[str]:
    """The import names of pyproject's [project] dependencies (each distribution here imports by its own name)."""
    import re
    import tomllib

    deps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    return {re.split(r"[<>=!~\[; ]", d, maxsplit=1)[0].strip().lower().replace("-", "_") for d in deps}


def _importorskips(source: str) -> list[tuple[int, str]]:
    """(line, module) of every ``pytest.importorskip("module")`` / ``importorskip("module")`` call in a source."""
    import ast

    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)
            if name == "importorskip" and node.args and isinstance(node.args[0], ast.Constant):
                found.append((node.lineno, str(node.args[0].value)))
    return found


def test_the_detector_finds_an_importorskip_of_a_hard_dependency():
    # negative control for the test below: the scan must see the pattern it forbids
    src = 'import pytest\nx = 1\npytest.importorskip("mavsdk")\nimportorskip("numpy.linalg")\n'
    assert _importorskips(src) == [(3, "mavsdk"), (4, "numpy.linalg")]
    assert {"mavsdk", "numpy", "pymavlink", "pyulog", "pandas", "matplotlib"} <= _hard_dependencies()


def test_no_test_skips_when_a_hard_dependency_fails_to_import():
    """A hard dependency (pyproject [project] dependencies) that fails to import must fail the tests that use it,
    never turn them into skips (issue 15 point 3: a broken native MAVSDK wheel would have skipped the MAVSDK
    flights). Optional extras (the cluster's dask) may still skip, with their reason."""
    hard = _hard_dependencies()
    bad = [f"{p.name}:{line}: importorskip({mod!r})"
           for p in sorted((REPO / "tests").rglob("*.py"))
           for line, mod in _importorskips(p.read_text())
           if mod.split(".")[0].lower() in hard]
    assert not bad, "hard dependencies must be imported plainly: " + "; ".join(bad)
