"""The committed mixer/ and px4_params/ files are current: regenerate them (the commands of
scripts/regen_all.sh) into tmp_path and compare byte for byte."""
from __future__ import annotations

import difflib
from pathlib import Path

import pytest

from tricopter_gcs.cli.main import main
from harness.paths import REPO



@pytest.fixture(scope="module")
def regenerated(tmp_path_factory):
    out = tmp_path_factory.mktemp("regen")
    for gains in ("paper", "tuned"):
        if gains == "tuned" and not (REPO / "tricopter_gcs" / "gains" / "tuned.toml").is_file():
            continue
        rc = main(["generate", "--vehicle", "paper", "--gains", gains, "--px4", "1.16", "--out", str(out)])
        assert rc == 0
    return out


@pytest.mark.parametrize("folder", ["mixer", "px4_params"])
def test_committed_files_are_current(regenerated, folder):
    committed = {p.name for p in (REPO / folder).iterdir() if p.name != "README.md"}
    fresh = {p.name for p in (regenerated / folder).iterdir()}
    assert committed == fresh, f"run scripts/regen_all.sh: files differ {sorted(committed ^ fresh)}"
    for name in sorted(fresh):
        a = (REPO / folder / name).read_text()
        b = (regenerated / folder / name).read_text()
        if a != b:
            diff = "".join(difflib.unified_diff(a.splitlines(True), b.splitlines(True), f"committed/{name}",
                                                f"regenerated/{name}", n=1))
            pytest.fail(f"{folder}/{name} is out of date (run scripts/regen_all.sh):\n{diff[:4000]}")


def test_readmes_say_who_writes(regenerated):
    for folder in ("mixer", "px4_params"):
        text = (REPO / folder / "README.md").read_text()
        assert "tricopter-gcs generate" in text and "regen_all.sh" in text
