from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# Where the shared data is: $KNEECTL_SHARED (the folder holding data/), else ../shared beside the
# checkout. .ci/run points it nowhere for a second pass, so that a test which needs the data
# without asking for it fails in CI rather than on a newcomer's fresh clone (issue 25).
SHARED = Path(os.environ.get("KNEECTL_SHARED") or REPO.parent / "shared")
SHARED_DATA = SHARED / "data"
FIXTURES = Path(__file__).resolve().parent / "fixtures"


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data not found at {SHARED_DATA} (tests on ../shared/data skipped)")
    return SHARED_DATA


@pytest.fixture
def gaitndd_fixture() -> Path:
    return FIXTURES / "gaitndd" / "control1_30s.hea"
