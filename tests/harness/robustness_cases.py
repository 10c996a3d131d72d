"""Bad-input cases of the command line, run as subprocesses: each must exit with its code (2 for bad input),
print one line on stderr and no traceback, write nothing, and with ``--json`` print a JSON object
``{"error": ..., "exit_code": ...}`` on stdout. Shared by tests/robustness/test_cli_cases.py and
benchmarks/robustness.py (which adds the long and generated cases).

A case runs in a fresh folder (its working directory, so that default output paths land there too) holding the
case's input files; ``{d}`` in its arguments is that folder, ``{ulog}`` a real PX4 log. Every file in the
folder is compared before and after the run: size, modification time and mode.
"""
from __future__ import annotations

import json
import os
import stat
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from harness.paths import CLI, DATA, ULOG, env

__all__ = ["Case", "Outcome", "CASES", "run_case", "is_root"]

#: a real log for the report cases (any readable ULog)
ULOG_FILE = ULOG / "frrs_motor_failure.ulg"


def is_root() -> bool:
    return hasattr(os, "geteuid") and os.geteuid() == 0


@dataclass(frozen=True)
class Case:
    name: str
    argv: tuple[str, ...]
    #: input files written into the case folder first (text or bytes)
    files: dict[str, str | bytes] = field(default_factory=dict)
    expect: int = 2
    #: text the error line must contain (a file, key, line or value)
    names: str = ""
    #: folders of the case folder made read-only (0500) before the run; root ignores permissions, so such a
    #: case is skipped under root
    readonly: tuple[str, ...] = ()
    #: False: the command has no --json option
    has_json: bool = True
    #: a case of the issue's list (#27 points 6-11) or one added here
    source: str = "added"
    #: this many seconds at most (the outputs are checked before the work)
    max_s: float | None = None
    #: a function writing large inputs into the folder (kept out of the table's memory)
    make: Callable[[Path], None] | None = None


@dataclass
class Outcome:
    case: str
    variant: str
    code: int | None
    seconds: float
    failures: list[str]
    stderr: str = ""
    skipped: str = ""


def _snapshot(d: Path) -> dict[str, tuple[int, int, int]]:
    out = {}
    for p in sorted(d.rglob("*")):
        try:
            s = p.lstat()
        except OSError:
            continue
        out[str(p.relative_to(d))] = (s.st_size if not stat.S_ISDIR(s.st_mode) else -1, s.st_mtime_ns, s.st_mode)
    return out


def run_case(case: Case, as_json: bool = False, timeout_s: float = 300.0, repo: Path | None = None) -> Outcome:
    """Run one case (``repo``: run the command line of that tree instead of this one)."""
    variant = "json" if as_json else "plain"
    if case.readonly and is_root():
        return Outcome(case.name, variant, None, 0.0, [], skipped="root ignores folder permissions")
    if as_json and not case.has_json:
        return Outcome(case.name, variant, None, 0.0, [], skipped="no --json option")
    with tempfile.TemporaryDirectory(prefix="robust-") as tmp:
        d = Path(tmp)
        for rel, content in case.files.items():
            p = d / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            if isinstance(content, bytes):
                p.write_bytes(content)
            else:
                p.write_text(content, encoding="utf-8")
        if case.make is not None:
            case.make(d)
        for rel in case.readonly:
            (d / rel).mkdir(parents=True, exist_ok=True)
        before = _snapshot(d)
        for rel in case.readonly:
            os.chmod(d / rel, 0o500)
        argv = [a.format(d=d, ulog=ULOG_FILE, data=DATA) for a in case.argv] + (["--json"] if as_json else [])
        t0 = time.perf_counter()
        try:
            e = env()
            if repo is not None:
                e["PYTHONPATH"] = str(repo)
            r = subprocess.run(CLI + argv, cwd=d, env=e, capture_output=True, text=True, timeout=timeout_s,
                               stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            return Outcome(case.name, variant, None, time.perf_counter() - t0, [f"no exit within {timeout_s:.0f} s"])
        finally:
            for rel in case.readonly:
                os.chmod(d / rel, 0o700)
        dt = time.perf_counter() - t0
        fails = []
        if "Traceback" in r.stderr:
            fails.append("traceback")
        if r.returncode != case.expect:
            fails.append(f"exit {r.returncode}, expected {case.expect}")
        lines = r.stderr.strip().splitlines()
        if len(lines) != 1:
            fails.append(f"{len(lines)} stderr lines")
        if case.names and case.names not in r.stderr:
            fails.append(f"error does not name {case.names!r}")
        if len(r.stderr) > 1000:
            fails.append(f"error line of {len(r.stderr)} characters")
        after = _snapshot(d)
        if after != before:
            changed = sorted(set(after.items()) ^ set(before.items()))
            fails.append("wrote or changed " + ", ".join(sorted({c[0] for c in changed}))[:200])
        if as_json:
            try:
                obj = json.loads(r.stdout)
                if not (isinstance(obj, dict) and isinstance(obj.get("error"), str)
                        and obj.get("exit_code") == r.returncode):
                    fails.append(f"JSON on stdout is not the error object: {r.stdout[:100]!r}")
            except ValueError:
                fails.append(f"stdout is not JSON: {r.stdout[:100]!r}")
        if max_s := case.max_s:
            if dt > max_s:
                fails.append(f"took {dt:.1f} s (checks come before the work: at most {max_s:g} s)")
        return Outcome(case.name, variant, r.returncode, dt, fails, r.stderr.strip()[:300])


def _opts(body: str) -> dict[str, str]:
    return {"o.toml": "[px4_output]\n" + body + "\n"}


HUGE_INT = "9" * 5000
DEEP = "a = " + "[" * 5000 + "]" * 5000 + "\n"
PLAN = (DATA / "hover_short.toml").read_text("utf-8")
CSV_OK = "speed_rad_s,thrust_n,torque_nm\n" + "".join(f"{w},{1e-5 * w * w:.6g},{1e-7 * w * w:.6g}\n"
                                                      for w in range(100, 1100, 100))
QGC_ROW = "1\t1\tCA_AIRFRAME\t8\t6\n"
GEN = ("generate", "--no-sim", "--out", "{d}/gen")


def _big_value(d: Path) -> None:
    """A 20 MB single-line value (issue #27 point 8)."""
    (d / "big.toml").write_text('[px4_output]\nairframe_id = "' + "x" * 20_000_000 + '"\n', encoding="utf-8")


def _header_log(d: Path) -> None:
    (d / "hdr.ulg").write_bytes(ULOG_FILE.read_bytes()[:16])


CASES: list[Case] = [
    # ---- generate --options (point 6)
    Case("options indoor_flow = \"no\"", GEN + ("--options", "o.toml"), _opts('indoor_flow = "no"'),
         names="indoor_flow", source="#27.6"),
    Case("options motor_outputs floats", GEN + ("--options", "o.toml"), _opts("motor_outputs = [1.9, 2.2, 3.7]"),
         names="motor_outputs", source="#27.6"),
    Case("options motor_outputs strings", GEN + ("--options", "o.toml"), _opts('motor_outputs = ["a", "b", "c"]'),
         names="motor_outputs", source="#27.6"),
    Case("options motor_outputs = 5", GEN + ("--options", "o.toml"), _opts("motor_outputs = 5"),
         names="motor_outputs", source="#27.6"),
    Case("options px4_output = 3", GEN + ("--options", "o.toml"), {"o.toml": "px4_output = 3\n"},
         names="px4_output", source="#27.6"),
    Case("options trim_margin = \"2\"", GEN + ("--options", "o.toml"), _opts('trim_margin = "2"'),
         names="trim_margin", source="#27.6"),
    Case("options servo_timer_group = \"x\"", GEN + ("--options", "o.toml"), _opts('servo_timer_group = "x"'),
         names="servo_timer_group", source="#27.6"),
    Case("options servo_output = \"4\"", GEN + ("--options", "o.toml"), _opts('servo_output = "4"'),
         names="servo_output", source="#27.6"),
    Case("options servo_output = 4.5", GEN + ("--options", "o.toml"), _opts("servo_output = 4.5"),
         names="o.toml", source="#27.6"),
    Case("options PWM out of PX4's range", GEN + ("--options", "o.toml"), _opts("motor_pwm_min_us = 9000"),
         names="o.toml"),
    Case("options unknown extra parameter", GEN + ("--options", "o.toml"),
         {"o.toml": "[px4_output.extra]\nNOT_A_PARAM = 1\n"}, names="o.toml"),
    Case("options 5,000-digit integer", GEN + ("--options", "o.toml"), _opts("airframe_id = " + HUGE_INT),
         names="line 2"),
    Case("options nested 5,000 deep", GEN + ("--options", "o.toml"), {"o.toml": DEEP}, names="o.toml",
         source="#27.8"),
    Case("options 20 MB value", GEN + ("--options", "big.toml"), make=_big_value, names="airframe_id",
         source="#27.8"),
    # ---- vehicle, gains
    Case("vehicle nested 5,000 deep", GEN + ("--vehicle", "v.toml"), {"v.toml": DEEP}, names="v.toml"),
    Case("vehicle mass = \"x\"", ("inertia", "--vehicle", "v.toml"),
         {"v.toml": (Path(__file__).resolve().parents[2] / "tricopter_gcs/vehicles/paper.toml").read_text()
          .replace("mass_kg = ", 'mass_kg = "x" #', 1)}, names="mass_kg"),
    Case("gains kp = \"x\"", ("simulate", "--gains", "g.toml", "--no-figures", "--out", "{d}/sim"),
         {"g.toml": (Path(__file__).resolve().parents[2] / "tricopter_gcs/gains/paper.toml").read_text()
          .replace("kp = 0.019", 'kp = "x"', 1)}, names="rate.roll.kp"),
    # ---- thresholds (point 8)
    Case("thresholds misspelt key", ("report", "{ulog}", "--thresholds", "t.toml", "--out", "{d}/rep"),
         {"t.toml": "[hover]\ntilt_eror_rad = 0.1\n"}, names="tilt_eror_rad", source="#27.8"),
    Case("thresholds negative", ("report", "{ulog}", "--thresholds", "t.toml", "--out", "{d}/rep"),
         {"t.toml": "[hover]\ntilt_error_rad = -1\n"}, names="tilt_error_rad"),
    # ---- plan (point 11)
    Case("hover-test missing plan", ("hover-test", "nope.toml"), names="nope.toml", source="#27.11"),
    Case("hover-test plan nested deep", ("hover-test", "p.toml"), {"p.toml": DEEP}, names="p.toml"),
    Case("hover-test plan wrong type", ("hover-test", "p.toml"),
         {"p.toml": PLAN.replace("box_half_m = 0.8", 'box_half_m = "0.8"')}, names="box_half_m"),
    # ---- .params / NSH (point 8)
    Case("params diff 5,000-digit INT32", ("params", "diff", "a.params", "b.params"),
         {"a.params": f"1\t1\tCA_AIRFRAME\t{HUGE_INT}\t6\n", "b.params": QGC_ROW}, names="a.params:1",
         source="#27.8"),
    Case("params push 5,000-digit INT32", ("params", "push", "a.params", "--dry-run", "--url", "udpin:127.0.0.1:9"),
         {"a.params": f"1\t1\tCA_AIRFRAME\t{HUGE_INT}\t6\n"}, names="a.params:1", source="#27.8"),
    Case("params diff NSH 5,000-digit", ("params", "diff", "a.nsh", "b.params"),
         {"a.nsh": f"param set CA_AIRFRAME {HUGE_INT}\n", "b.params": QGC_ROW}, names="a.nsh:1"),
    Case("params diff huge vehicle id", ("params", "diff", "a.params", "b.params"),
         {"a.params": f"{HUGE_INT}\t1\tCA_AIRFRAME\t8\t6\n", "b.params": QGC_ROW}, names="a.params:1"),
    # ---- CSV (point 8)
    Case("fit-thrust speed 1e308", ("fit-thrust", "t.csv"), {"t.csv": CSV_OK.replace("100,", "1e308,", 1)},
         names="line 2", source="#27.8"),
    Case("fit-thrust 200 kB cell", ("fit-thrust", "t.csv"), {"t.csv": CSV_OK.replace("100,", "z" * 200_000 + ",", 1)},
         names="t.csv"),
    Case("fit-thrust NaN", ("fit-thrust", "t.csv"), {"t.csv": CSV_OK.replace("100,", "nan,", 1)}, names="line 2"),
    # ---- link URLs, scheduler addresses (point 8)
    Case("url serial baud abc", ("params", "pull", "--url", "serial:/dev/ttyS0:abc"), names="abc", source="#27.8"),
    Case("url port 5,000 digits", ("params", "pull", "--url", "udpin:127.0.0.1:" + HUGE_INT), names="--url"),
    Case("url host 'a b'", ("params", "pull", "--url", "udpin:a b:14550"), names="a b"),
    Case("scheduler bogus: simulate", ("simulate", "--monte-carlo", "4", "--scheduler", "bogus", "--no-figures",
                                       "--out", "{d}/sim"), names="bogus", source="#27.8"),
    Case("scheduler bogus: tune", ("tune", "--scheduler", "bogus", "-o", "{d}/t.toml"), names="bogus",
         source="#27.8"),
    Case("scheduler bogus: report", ("report", "{ulog}", "{ulog}", "--scheduler", "bogus", "--out", "{d}/rep"),
         names="bogus", source="#27.8"),
    Case("scheduler local:0", ("tune", "--scheduler", "local:0"), names="local:0"),
    # ---- outputs checked before the work (point 7): a file where a folder is wanted fails for root too
    Case("report --out is a file", ("report", "{ulog}", "--out", "f"), {"f": "x"}, names="f", source="#27.7"),
    Case("fit-thrust --plot under a file", ("fit-thrust", "t.csv", "--plot", "f/x.png"), {"t.csv": CSV_OK, "f": "x"},
         names="f", source="#27.7"),
    Case("tune -o is a folder", ("tune", "-o", "sub"), {"sub/keep": "x"}, names="sub", source="#27.7", max_s=20),
    Case("simulate --out is a file", ("simulate", "--no-figures", "--out", "f"), {"f": "x"}, names="f",
         source="#27.7"),
    Case("simulate --out under a file", ("simulate", "--no-figures", "--out", "f/sim"), {"f": "x"}, names="f",
         source="#27.7"),
    Case("generate --out is a file", ("generate", "--out", "f"), {"f": "x"}, names="f", max_s=20),
    Case("generate mixer/ is a file", ("generate", "--no-sim", "--out", "g"), {"g/mixer": "x"}, names="mixer"),
    Case("hover-test --out is a file", ("hover-test", "{data}/hover_short.toml", "--out", "f", "--link-url", "none"),
         {"f": "x"}, names="f"),
    Case("params pull -o is a folder", ("params", "pull", "-o", "sub", "--url", "udpin:127.0.0.1:9"), {"sub/k": "x"},
         names="sub"),
    Case("report --fit-vehicle is a folder", ("report", "{ulog}", "--out", "{d}/rep", "--fit-vehicle", "sub"),
         {"sub/k": "x"}, names="sub"),
    Case("report read-only --out", ("report", "{ulog}", "--out", "ro/rep"), readonly=("ro",), names="ro",
         source="#27.7"),
    Case("fit-thrust read-only --plot", ("fit-thrust", "t.csv", "--plot", "ro/x.png"), {"t.csv": CSV_OK},
         readonly=("ro",), names="ro", source="#27.7"),
    Case("tune read-only -o", ("tune", "-o", "ro/t.toml"), readonly=("ro",), names="ro", source="#27.7", max_s=20),
    Case("simulate read-only --out", ("simulate", "--no-figures", "--out", "ro/sim"), readonly=("ro",), names="ro",
         source="#27.7"),
    Case("generate read-only --out", ("generate", "--out", "ro/gen"), readonly=("ro",), names="ro", max_s=20),
    # ---- report of a log cut to its header (point 9)
    Case("report of a 16-byte log", ("report", "hdr.ulg", "--out", "{d}/rep"), make=_header_log, names="hdr.ulg",
         source="#27.9"),
    # ---- more readers and options
    Case("vehicle is a folder", ("inertia", "--vehicle", "sub"), {"sub/k": "x"}, names="sub"),
    Case("vehicle not UTF-8", ("inertia", "--vehicle", "v.toml"), {"v.toml": b"\xff\xfe\x00bad"}, names="v.toml"),
    Case("params diff binary file", ("params", "diff", "a.params", "b.params"),
         {"a.params": bytes(range(256)), "b.params": QGC_ROW}, names="a.params"),
    Case("params diff NUL in a row", ("params", "diff", "a.params", "b.params"),
         {"a.params": "1\t1\tCA_AIR\x00FRAME\t8\t6\n", "b.params": QGC_ROW}, names="a.params:1"),
    Case("signing key wrong size", ("params", "pull", "--signing-key", "k.key", "--url", "udpin:127.0.0.1:9"),
         {"k.key": "abc"}, names="k.key"),
    Case("generate unknown PX4 version", ("generate", "--px4", "9.9", "--out", "{d}/g"), names="9.9"),
    Case("report --mass-kg nan", ("report", "{ulog}", "--mass-kg", "nan", "--out", "{d}/rep"), names="--mass-kg"),
    Case("report --params 5,000-digit INT32", ("report", "{ulog}", "--params", "a.params", "--out", "{d}/rep"),
         {"a.params": f"1\t1\tCA_AIRFRAME\t{HUGE_INT}\t6\n"}, names="a.params:1"),
    Case("report --against header-only log", ("report", "{ulog}", "--against", "hdr.ulg", "--out", "{d}/rep"),
         make=_header_log, names="hdr.ulg"),
    Case("simulate --duration nan", ("simulate", "--duration", "nan", "--no-figures", "--out", "{d}/sim"),
         names="--duration"),
    Case("hover-test --params missing", ("hover-test", "{data}/hover_short.toml", "--params", "nope.params"),
         names="nope.params"),
    Case("sitl bridge bad faults", ("sitl", "bridge", "--faults", "motor_failed=" + HUGE_INT), names="motor_failed",
         has_json=False),
    # ---- usage errors
    Case("generate without --out", ("generate",), names="--out"),
    Case("unknown option", ("report", "{ulog}", "--bogus"), names="--bogus"),
]
