#!/usr/bin/env python3
"""Mutation testing of the verdict modules (issue 28): mutmut 3, one module at a time, with the fast tests
that cover it.

    python scripts/mutation.py                       # every module of [tool.mutmut.modules] (pyproject.toml)
    python scripts/mutation.py --module envelope     # one (repeat --module for more)
    python scripts/mutation.py --ci --min-score 0.9  # the modules marked ci = true; exit 1 below the score
    python scripts/mutation.py --json                # the results as JSON on stdout
    python scripts/mutation.py --list                # the map: module -> file, functions, tests

Per module it prints the mutants (total, killed, survived, no tests, timeouts, equivalent), the score, and
each survivor's location and diff. Score = (killed + timeout) / (total - equivalent - skipped); a mutant no
selected test runs ("no tests") counts as a survivor.

How: each module runs in its own Python process (mutmut keeps its configuration and the imported copy of
the package in the process), in mutants/<module>/ (mutmut copies tricopter_gcs, sitl_bridge and tests/ there
and runs pytest in that folder; the mutated copy is imported first, the editable install's is never used).
ONE worker (`--max-children 1`): the machine is shared. Details: docs/mutation-testing.md.
"""
from __future__ import annotations

import argparse
import ast
import dataclasses
import glob
import json
import os
import platform
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MUTANTS = "mutants"           # mutmut's folder (in .gitignore); one sub-folder per module
CLASS_SEP = "ǁ"               # mutmut 3 names a method's mutants module.xǁClassǁmethod__mutmut_N

# mutmut's exit-code meanings (mutmut.stats.status_by_exit_code), grouped for the score
KILLED = {"killed", "caught by type check"}
TIMEOUT = {"timeout"}
SURVIVED = {"survived", "suspicious", "segfault"}
NO_TESTS = {"no tests"}
SKIPPED = {"skipped", "not checked", "check was interrupted by user"}


# ------------------------------------------------------------------------------------------ configuration
#: the keys a module's ``same_tests_as = "other"`` takes from that other module (when it has none of its own)
SHARED_TEST_KEYS = ("tests", "deselect", "timeout_s")


def load_config() -> dict:
    with open(REPO / "pyproject.toml", "rb") as f:
        cfg = tomllib.load(f)["tool"]["mutmut"]
    mods = cfg.get("modules", {})
    for mod in mods.values():
        other = mod.get("same_tests_as")
        if other is not None:
            if other not in mods:
                raise SystemExit(f"mutation.py: same_tests_as = {other!r} names no module of [tool.mutmut.modules]")
            for key in SHARED_TEST_KEYS:
                if key in mods[other]:
                    mod.setdefault(key, mods[other][key])
    return cfg


#: a test file importing one of these flies the loop (PX4, the bridge: tens of seconds a test): never a fast test
#: (tests/conftest.py marks the same files `loop`; `-m "not loop"` deselects them too)
LOOP_HARNESSES = ("hover_harness", "px4_harness", "vehicle_loop", "report_flight")


def _glob(pat: str) -> list[str]:
    return sorted(glob.glob(pat, root_dir=REPO, recursive=True))


def flies_the_loop(path: str) -> bool:
    import re

    text = (REPO / path).read_text(errors="replace")
    return bool(re.search(r"^\s*(from|import)\s+(harness\.)?(" + "|".join(LOOP_HARNESSES) + r")\b", text, re.M))


def expand_tests(mod: dict, left_out: list[str] | None = None) -> list[str]:
    """The module's test files, globs expanded (relative to the repository; ``tests/**/x.py`` finds x.py in
    tests/ or any folder under it). A glob matching nothing adds nothing; a plain path that does not exist is
    an error in the map. Files that import a loop harness are left out (named in ``left_out``)."""
    out: list[str] = []
    for pat in mod.get("tests", []):
        if any(c in pat for c in "*?["):
            out += [h for h in _glob(pat) if h.endswith(".py")]
        elif (REPO / pat).exists():
            out.append(pat)
        else:
            raise SystemExit(f"mutation.py: [tool.mutmut.modules] names {pat}, which does not exist")
    out = list(dict.fromkeys(out))
    slow = [t for t in out if flies_the_loop(t)]
    if left_out is not None:
        left_out += slow
    return [t for t in out if t not in slow]


def expand_deselect(mod: dict) -> list[str]:
    """``deselect`` entries ``path-or-glob::test``: one node id per file the glob finds."""
    out: list[str] = []
    for d in mod.get("deselect", []):
        pat, _, rest = d.partition("::")
        files = _glob(pat) if any(c in pat for c in "*?[") else [pat]
        out += [f"{f}::{rest}" for f in files]
    return out


def module_prefix(path: str) -> str:
    return path[:-3].replace("/", ".")


#: --sample K: the mutants whose number ends in these digits (a fixed, deterministic 1/K of them)
SAMPLE_DIGITS = {1: "*", 2: "*[02468]", 5: "*[05]", 10: "*0"}


def function_glob(path: str, func: str | None, sample: int = 1) -> str:
    """mutmut's mutant-name glob for one function: module.x_func__mutmut_N or module.xǁClassǁmethod__mutmut_N
    (every function of the module when ``func`` is None)."""
    tail = f"__mutmut_{SAMPLE_DIGITS[sample]}"
    if func is None:
        return f"{module_prefix(path)}.*{tail}"
    if "." in func:
        cls, meth = func.split(".", 1)
        return f"{module_prefix(path)}.x{CLASS_SEP}{cls}{CLASS_SEP}{meth}{tail}"
    return f"{module_prefix(path)}.x_{func}{tail}"


def in_scope(name: str, path: str, funcs: list[str], sample: int = 1) -> bool:
    import fnmatch

    return any(fnmatch.fnmatchcase(name, function_glob(path, f, sample)) for f in (funcs or [None]))


# ------------------------------------------------------------------------------------------ one module (child)
def run_inner(name: str, sample: int = 1, survivors: bool = False) -> int:
    """In its own process: configure mutmut for module ``name`` and run it, then write result.json.
    ``survivors``: test again only the mutants the last run left alive (mutants/<module>/result.json), with the
    tests as they are now; the others keep their result."""
    os.chdir(REPO)
    cfg_all = load_config()
    mod = cfg_all["modules"][name]
    path = mod["path"]
    funcs = mod.get("functions", [])
    tests = expand_tests(mod)
    mdir = Path(MUTANTS) / name
    selection = tests + [a for d in expand_deselect(mod) for a in ("--deselect", d)]
    # never a loop test (conftest marks them: tests/loop/, an instance fixture, a loop harness imported)
    selection += ["-m", mod.get("marker", "not slow and not loop")]

    import mutmut.configuration as mc

    base = mc._load_config()
    cfg = dataclasses.replace(
        base,
        only_mutate=[path],
        pytest_add_cli_args_test_selection=selection,
        # -n 0: in this process, whatever pyproject's addopts say (mutmut traces which tests reach a mutant in
        # its stats run, which it cannot see in xdist workers)
        pytest_add_cli_args=list(base.pytest_add_cli_args) + ["-n", "0", "-o", f"timeout={int(mod.get('timeout_s', 30))}"],
        mutants_dir=mdir,
        resolved_mutated_source_paths=[(REPO / mdir / p).resolve() for p in base.source_paths],
        log_file_path=str(mdir / "mutmut-debug.log"),
    )
    mc._config = cfg
    mdir.mkdir(parents=True, exist_ok=True)
    # conftest.py finds the real PX4 data at <repository>/../shared/data; in the copy the repository is
    # mutants/<module>, so mutants/shared points at the real one (tests that need it run instead of skipping)
    shared = REPO.parent / "shared"
    link = Path(MUTANTS) / "shared"
    if shared.is_dir() and not link.exists():
        try:
            link.symlink_to(shared, target_is_directory=True)
        except FileExistsError:
            pass

    from mutmut.__main__ import _run

    names = [function_glob(path, f, sample) for f in funcs] if funcs or sample > 1 else []
    if sample > 1 and not funcs:
        names = [function_glob(path, None, sample)]
    last = None
    if survivors:
        last = json.loads((mdir / "result.json").read_text())
        names = [m["name"] for m in last["mutants"] if m["status"] not in KILLED | TIMEOUT and "__ast_" not in m["name"]]
        if not names:
            print("mutation.py: no survivors left to test", file=sys.stderr)
            return 0
    t0 = time.monotonic()
    try:
        _run(names, 1)
    except SystemExit as exc:
        if exc.code not in (0, None):
            print(f"mutation.py: mutmut stopped with exit code {exc.code} (see the log above)", file=sys.stderr)
            return 2
    wall = time.monotonic() - t0

    from mutmut.mutation.data import SourceFileMutationData
    from mutmut.mutation.diff_apply import get_diff_for_mutant
    from mutmut.stats import status_by_exit_code

    m = SourceFileMutationData(path=Path(path))
    m.load()
    mutants = []
    for key, code in m.exit_code_by_key.items():
        if not in_scope(key, path, funcs, sample):
            continue
        status = status_by_exit_code[code]
        entry = {"name": key, "status": status}
        span = m.source_span_by_key.get(key)
        if span:
            entry["line"] = span.start_line if hasattr(span, "start_line") else span[0]
        if status not in KILLED | TIMEOUT:
            try:
                diff = get_diff_for_mutant(key, path=Path(path))
            except Exception as exc:  # noqa: BLE001 - a diff is a courtesy, the count is the result
                diff = f"(no diff: {exc})"
            entry["diff"] = [ln for ln in diff.splitlines()
                             if ln[:1] in "+-" and not ln.startswith(("+++", "---"))]
        mutants.append(entry)
    if last is not None:
        # mutmut forgets every result when one of its cache files changes (pyproject.toml among them): a mutant
        # not tested again keeps the last run's result
        before = {m["name"]: m for m in last["mutants"] if "__ast_" not in m["name"]}
        again = set(names)
        mutants = [before[m["name"]] if m["name"] not in again and m["status"] in SKIPPED and m["name"] in before
                   else m for m in mutants]
    if mod.get("decorated") and sample == 1:
        if last is not None:  # the decorated mutants: only the survivors again, the others as they were
            keep = [m for m in last["mutants"] if "__ast_" in m["name"]]
            again = {m["name"] for m in keep if m["status"] not in KILLED | TIMEOUT}
            mutants += [m for m in keep if m["name"] not in again]
            mutants += [m for m in run_decorated(name, mod, selection) if m["name"] in again]
        else:
            mutants += run_decorated(name, mod, selection)
        wall = time.monotonic() - t0
    out = {"module": name, "path": path, "functions": funcs, "decorated": mod.get("decorated", []), "tests": tests,
           "deselect": expand_deselect(mod), "sample": sample, "wall_s": round(wall, 1), "mutants": mutants}
    (mdir / "result.json").write_text(json.dumps(out, indent=1))
    return 0


# ------------------------------------------------------------------------------------------ decorated functions
# mutmut 3 never mutates a decorated function (a @property breaks its trampolines), and Criterion.passed or
# PushReport.ok are verdicts. `decorated = ["Class.prop"]` in a module's map: this small AST mutator mutates
# them, one mutant at a time, in a plain copy (mutants/<module>-decorated/), and runs the module's tests on it.
_FLIP = {ast.Eq: ast.NotEq, ast.NotEq: ast.Eq, ast.Lt: ast.GtE, ast.GtE: ast.Lt, ast.Gt: ast.LtE, ast.LtE: ast.Gt,
         ast.Is: ast.IsNot, ast.IsNot: ast.Is, ast.In: ast.NotIn, ast.NotIn: ast.In}
_BOUNDARY = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt}


def _mutations(node: ast.AST) -> list[tuple[str, object]]:
    """(kind, argument) of every mutation of one node."""
    out: list[tuple[str, object]] = []
    if isinstance(node, ast.Compare):
        for k, op in enumerate(node.ops):
            if type(op) in _FLIP:
                out.append(("cmp", (k, _FLIP[type(op)])))
            if type(op) in _BOUNDARY:
                out.append(("cmp", (k, _BOUNDARY[type(op)])))
    elif isinstance(node, ast.BoolOp):
        out.append(("boolop", None))
    elif isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.Not, ast.USub)):
        out.append(("unwrap", "operand"))
    elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ("abs", "bool", "float") \
            and len(node.args) == 1:
        out.append(("unwrap", "arg0"))
    elif isinstance(node, ast.IfExp):
        out.append(("ifexp", None))
    elif isinstance(node, ast.Constant):
        v = node.value
        if isinstance(v, bool):
            out.append(("const", not v))
        elif isinstance(v, (int, float)):
            out += [("const", v + 1), ("const", v - 1)]
        elif isinstance(v, str):
            out.append(("const", f"XX{v}XX"))
    elif isinstance(node, ast.Return) and node.value is not None and \
            not isinstance(node.value, (ast.Constant, ast.Compare, ast.UnaryOp)):  # those: the mutants above
        out.append(("return", None))
    return out


def _apply(fn: ast.AST, index: int, kind: str, arg: object) -> ast.AST:
    import copy

    fn = copy.deepcopy(fn)
    nodes = list(ast.walk(fn))
    target = nodes[index]
    if kind == "cmp":
        k, op = arg
        target.ops[k] = op()
    elif kind == "boolop":
        target.op = ast.Or() if isinstance(target.op, ast.And) else ast.And()
    elif kind == "ifexp":
        target.body, target.orelse = target.orelse, target.body
    elif kind == "const":
        target.value = arg
    elif kind == "return":
        target.value = ast.UnaryOp(op=ast.Not(), operand=target.value)
    elif kind == "unwrap":
        new = target.operand if arg == "operand" else target.args[0]
        for parent in nodes:
            for field, val in ast.iter_fields(parent):
                if val is target:
                    setattr(parent, field, new)
                elif isinstance(val, list):
                    for i, x in enumerate(val):
                        if x is target:
                            val[i] = new
    return fn


def _find_function(tree: ast.Module, qual: str) -> ast.FunctionDef:
    parts = qual.split(".")
    body = tree.body
    node = None
    for name in parts:
        node = next(n for n in body if isinstance(n, (ast.ClassDef, ast.FunctionDef)) and n.name == name)
        body = node.body
    return node


def run_decorated(name: str, mod: dict, selection: list[str]) -> list[dict]:
    import difflib

    path = mod["path"]
    work = REPO / MUTANTS / f"{name}-decorated"
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    for d in ("tricopter_gcs", "sitl_bridge", "tests"):
        shutil.copytree(REPO / d, work / d, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy2(REPO / "pyproject.toml", work / "pyproject.toml")
    src = (REPO / path).read_text()
    lines = src.splitlines(keepends=True)
    tree = ast.parse(src)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(PYTHONPATH=str(work), PYTHONDONTWRITEBYTECODE="1")
    timeout = int(mod.get("timeout_s", 30))

    def pytest_rc() -> int | None:
        try:
            return subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-n", "0",
                                   "-o", f"timeout={timeout}", *selection], cwd=work, env=env,
                                  capture_output=True, text=True, timeout=20 * timeout).returncode
        except subprocess.TimeoutExpired:
            return None

    if pytest_rc() != 0:  # the copy itself must pass, or every mutant would look killed
        raise SystemExit(f"mutation.py: the tests fail on the unmutated copy {work}: no decorated mutants")
    out = []
    for qual in mod.get("decorated", []):
        import copy

        fn = _find_function(tree, qual)
        plain = copy.deepcopy(fn)   # keeps the file's line numbers
        plain.decorator_list = []
        orig_text = ast.unparse(plain).splitlines()
        pad = " " * fn.col_offset
        n = 0
        for index, node in enumerate(ast.walk(plain)):
            for kind, arg in _mutations(node):
                n += 1
                mutant = _apply(plain, index, kind, arg)
                text = ast.unparse(mutant).splitlines()
                if text == orig_text:
                    continue
                body = "".join(pad + ln + "\n" for ln in text)
                new = "".join(lines[:fn.lineno - 1]) + body + "".join(lines[fn.end_lineno:])
                (work / path).write_text(new)
                rc = pytest_rc()
                status = "timeout" if rc is None else {0: "survived", 5: "no tests"}.get(rc, "killed")
                diff = [d for d in difflib.unified_diff(orig_text, text, lineterm="", n=0)
                        if d[:1] in "+-" and not d.startswith(("+++", "---"))]
                line = getattr(node, "lineno", fn.lineno)
                entry = {"name": f"{module_prefix(path)}.{qual}__ast_{n}", "status": status, "line": line}
                if status not in ("killed", "timeout"):
                    entry["diff"] = ["-" + pad + d[1:] if d[0] == "-" else "+" + pad + d[1:] for d in diff]
                out.append(entry)
    (work / path).write_text(src)
    return out


# ------------------------------------------------------------------------------------------ summary
def summarise(res: dict, equivalent: list[dict]) -> dict:
    marks = {e["mutant"]: e for e in equivalent}
    counts = {k: 0 for k in ("total", "killed", "survived", "no_tests", "timeout", "equivalent", "skipped")}
    survivors, warnings = [], []
    for mu in res["mutants"]:
        st = mu["status"]
        counts["total"] += 1
        mark = marks.get(mu["name"])
        if st in KILLED:
            counts["killed"] += 1
            if mark:
                warnings.append(f"{mu['name']} is marked equivalent but a test kills it: remove the mark")
        elif st in TIMEOUT:
            counts["timeout"] += 1
        elif st in SKIPPED:
            counts["skipped"] += 1
        else:
            if mark and mark.get("line", "").strip() in [d.strip() for d in mu.get("diff", [])]:
                counts["equivalent"] += 1
                mu = {**mu, "equivalent": mark.get("reason", "")}
                survivors.append(mu)
                continue
            if mark:
                warnings.append(f"{mu['name']}: the equivalent mark's line {mark.get('line')!r} is not in its diff "
                                f"(the code changed? the mark is ignored)")
            counts["no_tests" if st in NO_TESTS else "survived"] += 1
            survivors.append(mu)
    scored = counts["total"] - counts["equivalent"] - counts["skipped"]
    score = (counts["killed"] + counts["timeout"]) / scored if scored else None
    return {"module": res["module"], "path": res["path"], "functions": res["functions"],
            "decorated": res.get("decorated", []), "tests": res["tests"],
            "sample": res.get("sample", 1), "wall_s": res["wall_s"], **counts, "score": None if score is None else round(score, 4),
            "survivors": survivors, "warnings": warnings}


def print_summary(s: dict) -> None:
    print(f"\n== {s['module']}: {s['path']}" + (f" ({', '.join(s['functions'])})" if s["functions"] else ""))
    if s.get("decorated"):
        print(f"   decorated (mutated by mutation.py's AST mutator, not mutmut): {', '.join(s['decorated'])}")
    print(f"   tests: {', '.join(s['tests']) or '(none)'}")
    if s.get("sample", 1) > 1:
        print(f"   sample: 1/{s['sample']} of the mutants (numbers ending in {SAMPLE_DIGITS[s['sample']][1:]})")
    if s.get("error"):
        print(f"   {s['error']}")
        return
    score = "n/a" if s["score"] is None else f"{100 * s['score']:.1f} %"
    print(f"   mutants {s['total']}: killed {s['killed']}, survived {s['survived']}, no tests {s['no_tests']}, "
          f"timeout {s['timeout']}, equivalent {s['equivalent']}, skipped {s['skipped']}; score {score}; "
          f"{s['wall_s']:.0f} s")
    for mu in s["survivors"]:
        tag = "equivalent" if "equivalent" in mu else mu["status"]
        print(f"   -- {s['path']}:{mu.get('line', '?')}  {mu['name'].rsplit('.', 1)[-1]}  [{tag}]")
        for d in mu.get("diff", []):
            print(f"        {d}")
        if "equivalent" in mu:
            print(f"        (equivalent: {mu['equivalent']})")
    for w in s["warnings"]:
        print(f"   WARNING: {w}")


def machine() -> dict:
    model = ""
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                model = ln.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    from importlib.metadata import version

    return {"nproc": os.cpu_count(), "cpu": model or platform.processor(), "python": platform.python_version(),
            "mutmut": version("mutmut"),
            "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime())}


# ------------------------------------------------------------------------------------------ main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--module", action="append", help="a module of [tool.mutmut.modules] (repeatable)")
    ap.add_argument("--ci", action="store_true", help="the modules marked ci = true")
    ap.add_argument("--min-score", type=float, help="exit 1 when a module scores below this (0..1)")
    ap.add_argument("--json", action="store_true", help="print the results as JSON instead of text")
    ap.add_argument("--summary", type=Path, help="also write a small JSON summary (no diffs) to this file")
    ap.add_argument("--keep", action="store_true",
                    help="reuse mutants/<module> from the last run (mutmut re-tests only what changed); "
                         "default: start fresh, so that every mutant meets the current tests")
    ap.add_argument("--sample", type=int, choices=sorted(SAMPLE_DIGITS), default=1,
                    help="test a fixed 1/K of the mutants (those whose number ends in 0 or 5 for K=5, ...): "
                         "a quicker estimate of the score, for CI")
    ap.add_argument("--survivors", action="store_true",
                    help="with the last run's mutants/<module>/ (implies --keep): test again only the mutants it "
                         "left alive, with today's tests (after writing tests for them)")
    ap.add_argument("--list", action="store_true", help="print the module -> tests map and exit")
    ap.add_argument("--verbose", action="store_true", help="show mutmut's own output")
    ap.add_argument("--inner", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.inner:
        return run_inner(a.inner, a.sample, a.survivors)

    cfg = load_config()
    mods = cfg["modules"]
    names = a.module or ([n for n, m in mods.items() if m.get("ci")] if a.ci else list(mods))
    unknown = [n for n in names if n not in mods]
    if unknown:
        ap.error(f"unknown module(s) {', '.join(unknown)}; known: {', '.join(mods)}")
    if a.list:
        for n in names:
            m = mods[n]
            print(f"{n}: {m['path']}" + (f"  functions {', '.join(m['functions'])}" if m.get("functions") else ""))
            slow: list[str] = []
            print(f"    tests (today): {', '.join(expand_tests(m, slow)) or '(none)'}   patterns: {', '.join(m['tests'])}")
            for t in slow:
                print(f"    left out (imports a loop harness): {t}")
            for d in expand_deselect(m):
                print(f"    deselected: {d}")
        return 0

    results, rc = [], 0
    for n in names:
        m = mods[n]
        tests = expand_tests(m)
        mdir = REPO / MUTANTS / n
        if not tests:
            # never start mutmut without tests: an empty selection makes pytest run the whole suite
            s = {"module": n, "path": m["path"], "functions": m.get("functions", []), "tests": [], "wall_s": 0.0,
                 "score": None, "error": "no covering test exists yet (patterns: " + ", ".join(m["tests"]) + ")"}
            results.append(s)
            if not a.json:
                print_summary(s)
            continue
        if a.survivors and not (mdir / "result.json").exists():
            ap.error(f"--survivors: no earlier run of {n} (mutants/{n}/result.json)")
        if not (a.keep or a.survivors) and mdir.exists():
            shutil.rmtree(mdir)
        mdir.mkdir(parents=True, exist_ok=True)
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        env["PYTHONPATH"] = str(REPO)  # the repository's own package, never another worktree's editable install
        log = mdir.parent / f"{n}.log"
        t0 = time.monotonic()
        with open(log, "w") as lf:
            p = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--inner", n, "--sample", str(a.sample)]
                               + (["--survivors"] if a.survivors else []), cwd=REPO, env=env,
                               stdout=None if a.verbose else lf, stderr=subprocess.STDOUT if not a.verbose else None)
        total_wall = time.monotonic() - t0
        rf = mdir / "result.json"
        if p.returncode != 0 or not rf.exists():
            s = {"module": n, "path": m["path"], "functions": m.get("functions", []), "tests": tests,
                 "wall_s": round(total_wall, 1), "score": None,
                 "error": f"mutmut failed (exit {p.returncode}); its output: {log.relative_to(REPO)}"}
            rc = max(rc, 2)
        else:
            s = summarise(json.loads(rf.read_text()), cfg.get("equivalent", []))
            s["wall_s"] = round(total_wall, 1)  # mutant generation, stats and clean run included
        results.append(s)
        if not a.json:
            print_summary(s)
        if a.min_score is not None and (s["score"] is None or s["score"] < a.min_score):
            rc = max(rc, 1)
    doc = {"machine": machine(), "min_score": a.min_score, "modules": results}
    if a.json:
        print(json.dumps(doc, indent=1))
    if a.summary:
        small = {"machine": doc["machine"], "modules": [
            {k: v for k, v in r.items() if k not in ("survivors", "warnings")} |
            {"survivors": [x["name"] for x in r.get("survivors", []) if "equivalent" not in x]} for r in results]}
        a.summary.write_text(json.dumps(small, indent=1) + "\n")
    if not a.json and a.min_score is not None:
        print(f"\nminimum score {a.min_score:.2f}: {'met' if rc == 0 else 'NOT met'}")
    return rc


if __name__ == "__main__":
    sys.exit(main())
