from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
FIXTURES = Path(__file__).resolve().parent / "fixtures"


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data not found at {SHARED_DATA} (tests on ../shared/data skipped)")
    return SHARED_DATA


@pytest.fixture
def gaitndd_fixture() -> Path:
    return FIXTURES / "gaitndd" / "control1_30s.hea"
