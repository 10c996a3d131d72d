"""Shared fixtures. Real PX4 data is read from ../shared/data (never copied); tests skip without it."""
from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = (REPO.parent / "shared" / "data").resolve()


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real PX4 data folder {SHARED_DATA} is absent (it sits beside the repository in the workplace)")
    return SHARED_DATA


@pytest.fixture(scope="session")
def paper_vehicle():
    from tricopter_gcs.io import load_vehicle

    return load_vehicle()


@pytest.fixture(scope="session")
def paper_gains():
    from tricopter_gcs.io import load_gains

    return load_gains("paper")
