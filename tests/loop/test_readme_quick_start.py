"""The README's quick start, run as written: its shell block, from an empty folder, on a free instance, with
`tricopter-gcs` on PATH as a user has it after `pip install .` (this checkout's code). Every command must
succeed (`set -e`), both hover tests must pass their criteria, and the second flight must fly the file
generated from the fitted vehicle."""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys

from harness.paths import REPO, env

TIMEOUT_S = 1200.0


def quick_start_block() -> str:
    text = (REPO / "README.md").read_text()
    section = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    m = re.search(r"```sh\n(.*?)```", section, re.S)
    assert m, "no ```sh block in the README's quick start"
    return m.group(1)


def test_the_quick_start_block_is_short_and_uses_instance_0():
    block = quick_start_block()
    assert len(block.splitlines()) <= 30
    assert block.count("--instance 0") == 6  # no loop: the README's text (sitl up, two pushes, the reboot, two hover tests)
    assert "cd " not in block  # from whatever folder the user is in


def test_the_quick_start_runs_from_an_empty_folder(tmp_path, loop_instance):
    block = quick_start_block().replace("--instance 0", f"--instance {loop_instance}")  # no loop: a free one
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    exe = bin_dir / "tricopter-gcs"
    exe.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m tricopter_gcs.cli "$@"\n')
    exe.chmod(0o755)
    work = tmp_path / "user"
    work.mkdir()
    script = "set -euo pipefail\n" + block + "wait\n"
    e = env()
    e["PATH"] = f"{bin_dir}{os.pathsep}{e['PATH']}"
    p = subprocess.Popen(["bash", "-c", script], cwd=work, env=e, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, start_new_session=True)
    try:
        out, _ = p.communicate(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGINT)  # the loop and the script: the process group this test started
        out, _ = p.communicate(timeout=60)
        raise AssertionError(f"the quick start did not finish within {TIMEOUT_S:g} s:\n{out[-4000:]}")
    print(out[-6000:])
    assert p.returncode == 0, out[-4000:]
    for flight in ("flight1", "flight2"):
        res = json.loads((work / flight / "results.json").read_text())
        assert res["status"] == "passed", (flight, res["message"])
        assert (work / flight / "flight.ulg").stat().st_size > 100_000
        assert "\x1b[" not in (work / flight / "mavsdk.log").read_text()
    # the first flight named no file: its gate compared the vehicle with what generate makes for the vehicle file
    gate1 = {g["gate"]: g for g in json.loads((work / "flight1" / "results.json").read_text())["gates"]}["parameters"]
    assert gate1["passed"] and gate1["detail"].startswith("vehicle parameters equal the configuration 'generate "
                                                          "--vehicle my-tricopter.toml --gains tuned' makes"), gate1
    # the second flight flew the configuration generated from the fitted vehicle
    fitted = (work / "fitted.toml").read_text()
    assert "# fitted (was " in fitted
    second = (work / "config2" / "px4_params" / "abara-single-tilt-tricopter-tuned.params").read_text()
    assert second.splitlines()[0].endswith("tricopter-gcs generate --vehicle fitted.toml --gains tuned --px4 1.16")
    assert (work / "flight2" / "params.params").read_text() != (work / "flight1" / "params.params").read_text()
    for r in ("report1", "report2"):
        assert json.loads((work / r / "flight.report.json").read_text())["sections"]["hover"]["numbers"]
    assert "sitl up: ready" in (work / "sitl-up.log").read_text()
