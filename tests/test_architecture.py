"""The import rules of pyproject.toml ([tool.importlinter]) hold: run import-linter on the installed tree."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path
from harness.paths import REPO



def test_import_contracts_hold(repo):
    exe = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))
    r = subprocess.run([exe, str(repo / "pyproject.toml")], cwd=repo, capture_output=True, text=True)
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


# ----------------------------------------------------------------------------- no fixed loop instances
# A loop instance fixes its ports (harness.instances); a test or benchmark that names one by number collides
# with a parallel worker or a second suite on the machine. They take a free one (the fixtures loop_instance /
# module_instance, or harness.instances.take_instance()); ports are derived from that number, never typed.
_FIXED_INSTANCE = [
    (r"\b(?:4560|14540|14550|14580|18570|24600)\s*\+\s*\d", "a port base plus a literal instance"),
    (r"\binstance\s*=\s*\d", "instance= with a literal number"),
    (r"[\"']--instance[\"']\s*,\s*[\"']?\d", "--instance with a literal number"),
    (r"--instance \d", "--instance with a literal number"),
    (r"[\"']--instance[\"'][^\n]*default=\d", "an --instance option with a fixed default"),
]


def _fixed_instances(source: str) -> list[tuple[int, str]]:
    import re

    return [(source.count("\n", 0, m.start()) + 1, why) for pattern, why in _FIXED_INSTANCE
            for m in re.finditer(pattern, source)]


def test_the_detector_finds_fixed_instances():
    # negative control for the test below
    src = ('a = 14550 + 3\nrun(["sitl", "up", "--instance", "40"])\nLoop(tmp, instance=61)\n'
           'ap.add_argument("--instance", type=int, default=88)\n"python bench.py --instance 60"\n'
           'ok = 14550 + n\nrun(["--instance", str(n)])\n')
    assert sorted(_fixed_instances(src)) == [(1, "a port base plus a literal instance"),
                                             (2, "--instance with a literal number"),
                                             (3, "instance= with a literal number"),
                                             (4, "an --instance option with a fixed default"),
                                             (5, "--instance with a literal number")]


def test_no_fixed_loop_instance_in_tests_or_benchmarks(repo):
    files = sorted((repo / "tests").rglob("*.py")) + sorted((repo / "benchmarks").glob("*.py"))
    this = Path(__file__).resolve()
    bad = [f"{p.relative_to(repo)}:{line}: {why}" for p in files if p.resolve() != this
           for line, why in _fixed_instances(p.read_text())]
    assert not bad, "take a free instance (harness.instances): " + "; ".join(bad)
