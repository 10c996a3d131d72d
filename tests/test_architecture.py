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


# ----------------------------------------------------------------------------- px4 holds formats only
# tricopter_gcs.px4 is PX4's formats (parameters, allocation, files); the simulations that fly PX4's structure
# live in tricopter_gcs.sim, one layer up. The layers contract (run above) enforces it; these two tests say so
# by name: the contract's order, and a direct scan that also sees imports inside functions.
def _layer_index(layers: list[str], package: str) -> int:
    return next(i for i, layer in enumerate(layers) if package in (p.strip() for p in layer.split("|")))


def test_the_layers_contract_puts_px4_below_sim(repo):
    import tomllib

    contracts = tomllib.loads((repo / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]
    layers = next(c["layers"] for c in contracts if c["type"] == "layers")
    assert _layer_index(layers, "tricopter_gcs.sim") < _layer_index(layers, "tricopter_gcs.px4"), layers


def _imports_of(source: str, package: str) -> list[int]:
    """Lines of every import of ``package`` or a module inside it (top level or inside a function)."""
    import ast

    def inside(name: str | None) -> bool:
        return name is not None and (name == package or name.startswith(package + "."))

    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import) and any(inside(a.name) for a in node.names):
            found.append(node.lineno)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and (
                inside(node.module) or (node.module == package.rpartition(".")[0]
                                        and any(a.name == package.rpartition(".")[2] for a in node.names))):
            found.append(node.lineno)
    return sorted(found)


def test_the_detector_finds_imports_of_sim():
    # negative control for the test below
    src = ("import tricopter_gcs.sim.closed_loop\nfrom tricopter_gcs.simulate import x\n"
           "def f():\n    from tricopter_gcs.sim.gain_check import hover_check\n"
           "from tricopter_gcs import sim\nfrom tricopter_gcs.px4 import allocation\n")
    assert _imports_of(src, "tricopter_gcs.sim") == [1, 4, 5]


def test_no_px4_module_imports_sim(repo):
    bad = [f"{p.relative_to(repo)}:{line}" for p in sorted((repo / "tricopter_gcs" / "px4").rglob("*.py"))
           for line in _imports_of(p.read_text(), "tricopter_gcs.sim")]
    assert not bad, "tricopter_gcs.px4 holds PX4's formats; simulations go in tricopter_gcs.sim: " + "; ".join(bad)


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

    lines = source.splitlines()
    found = [(source.count("\n", 0, m.start()) + 1, why) for pattern, why in _FIXED_INSTANCE
             for m in re.finditer(pattern, source)]
    # a number that starts no loop (an option parsed and refused, text matched) says so on its line
    return [(n, why) for n, why in found if "# no loop" not in lines[n - 1]]


def test_the_detector_finds_fixed_instances():
    # negative control for the test below
    src = ('a = 14550 + 3\nrun(["sitl", "up", "--instance", "40"])\nLoop(tmp, instance=61)\n'
           'ap.add_argument("--instance", type=int, default=88)\n"python bench.py --instance 60"\n'
           'ok = 14550 + n\nrun(["--instance", str(n)])\nmain(["--instance", "3"])  # no loop: refused\n')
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


# ----------------------------------------------------------------------------- each PX4 fact once
# Each fact has one owner module; a second definition anywhere else in the package (or the test harness,
# which decodes modes too) fails here. The patterns match definitions (tables, literals, bit arithmetic),
# not uses of the owner's names.
_FACTS = [
    ("g", ("tricopter_gcs/constants.py",), r"\b9\.8066|\b9\.81\b"),
    ("custom-mode decoding", ("tricopter_gcs/px4/modes.py",), r"custom_mode\)?\s*>>|<<\s*16\)?\s*\|"),
    ("custom-mode table", ("tricopter_gcs/px4/modes.py",),
     r"[\"']AUTO_LOITER[\"']\s*:\s*\(|^[ \t]+LOITER\s*=\s*3\b|^[ \t]+OFFBOARD\s*=\s*6\b|^[ \t]+ON_GROUND\s*=\s*1\b"),
    ("vehicle_status / MAV_TYPE names", ("tricopter_gcs/px4/modes.py",),
     r"\b4\s*:\s*[\"']AUTO_LOITER[\"']|\b15\s*:\s*[\"']tricopter[\"']"),
    ("MAV type / autopilot id", ("tricopter_gcs/px4/modes.py",),
     r"^[ \t]*(MAV_TYPE_TRICOPTER|MAV_AUTOPILOT_PX4|(MAV_)?MODE_FLAG_\w+|ARMED_FLAG)\s*=\s*\d"),
    ("output functions", ("tricopter_gcs/px4/output_map.py",), r"\(101,\s*102,\s*103|\b101\s*\+\s*i\b"),
    ("MAVLink parameter and reboot facts", ("tricopter_gcs/px4/modes.py",),
     r"^[ \t]*(HASH_CHECK_NAME|MAV_PARAM_TYPE_UINT32|(MAV_)?CMD_PREFLIGHT_REBOOT_SHUTDOWN)\s*=\s*[\"'\d]"),
    ("PX4 software version word", ("sitl_bridge/vehicle/telemetry.py",), r"\b0x011000FF\b"),
    ("CA_* values typed by hand", ("tricopter_gcs/px4/airframe.py", "tricopter_gcs/px4/output_map.py"),
     r"[\"']CA_SV_TL0_(MINA|MAXA|TD)[\"']\s*:\s*-?\d"),
    ("quaternion helper", ("tricopter_gcs/model/frames.py",),
     r"^[ \t]*def\s+(_?q(mul|inv|norm|zaxis|_from\w*)|quat_(from|to|multiply|conjugate|normalize|z_axis)\w*|"
     r"euler_from_quat|rot_from_quat)\s*\("),
]
#: known second definitions, each with the reason it stays for now
_FACT_EXCEPTIONS: set[tuple[str, str]] = set()


def _second_definitions(sources: dict[str, str]) -> list[str]:
    """``path:line: fact`` of every definition of a fact outside its owner (``sources``: path -> text)."""
    import re

    out = set()
    for fact, owners, pattern in _FACTS:
        rx = re.compile(pattern, re.M)
        for path, text in sources.items():
            if path in owners or (fact, path) in _FACT_EXCEPTIONS:
                continue
            out |= {f"{path}:{text.count(chr(10), 0, m.start()) + 1}: {fact}" for m in rx.finditer(text)}
    return sorted(out)


def test_the_detector_finds_second_definitions():
    # negative control: the definitions as they stood before tricopter_gcs/px4/modes.py
    src = {
        "sitl_bridge/vehicle/estimator.py": "G_M_S2 = 9.80665\n\ndef quat_from_euler(roll, pitch, yaw):\n    pass\n",
        "tricopter_gcs/link/commands.py": 'PX4_MODES = {\n    "AUTO_LOITER": (4, 3),\n}\n'
                                          "def decode_px4_mode(custom_mode):\n"
                                          "    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF\n",
        "sitl_bridge/vehicle/commander.py": "class SubMode(IntEnum):\n    NONE = 0\n    LOITER = 3\n"
                                            "def custom_mode_of(main, sub=0):\n    return (int(main) << 16) | (int(sub) << 24)\n",
        "sitl_bridge/vehicle/app.py": 'MAV_TYPE_TRICOPTER = 15\nairframe = {"CA_SV_TL0_MINA": -45.0}\n',
        "sitl_bridge/plant.py": "        if v is not None and int(v) in (101, 102, 103, 201):\n",
        "tricopter_gcs/analysis/base.py": 'NAV_STATES = {\n    0: "MANUAL", 4: "AUTO_LOITER",\n}\n',
        "tricopter_gcs/sim/px4_structure.py": "@njit\ndef _qmul(a, b):\n    pass\n",
        "tricopter_gcs/px4/modes.py": "def decode_custom_mode(custom_mode):\n    return (custom_mode >> 16) & 0xFF\n",
    }
    found = _second_definitions(src)
    assert found == sorted([
        "sitl_bridge/vehicle/estimator.py:1: g", "sitl_bridge/vehicle/estimator.py:3: quaternion helper",
        "tricopter_gcs/link/commands.py:2: custom-mode table", "tricopter_gcs/link/commands.py:5: custom-mode decoding",
        "sitl_bridge/vehicle/commander.py:3: custom-mode table",
        "sitl_bridge/vehicle/commander.py:5: custom-mode decoding",
        "sitl_bridge/vehicle/app.py:1: MAV type / autopilot id", "sitl_bridge/vehicle/app.py:2: CA_* values typed by hand",
        "sitl_bridge/plant.py:1: output functions", "tricopter_gcs/analysis/base.py:2: vehicle_status / MAV_TYPE names",
        "tricopter_gcs/sim/px4_structure.py:2: quaternion helper",
    ]), found


def test_each_px4_fact_is_defined_once(repo):
    files = [p for d in ("tricopter_gcs", "sitl_bridge", "tests/harness") for p in sorted((repo / d).rglob("*.py"))]
    found = _second_definitions({p.relative_to(repo).as_posix(): p.read_text() for p in files})
    assert not found, "use the owner module (see _FACTS): " + "; ".join(found)


def test_every_long_tier_entry_names_a_test():
    """The long tier (tests/conftest.py LONG) names existing test files and functions: a renamed test would
    otherwise silently move back into the default tier or out of both."""
    import re

    from conftest import LONG

    missing = []
    for entry in LONG:
        path, _, rest = entry.partition("::")
        f = REPO / path
        if not f.is_file():
            missing.append(entry)
            continue
        name = re.split(r"[\[:]", rest, maxsplit=1)[0] if rest else ""
        if name and not re.search(rf"^def {re.escape(name)}\(", f.read_text(), re.M):
            missing.append(entry)
    assert not missing, missing
