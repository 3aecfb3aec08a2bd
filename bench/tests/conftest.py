"""Shared paths for the study tests; ctest runs them with PYTHONPATH=bench and GROVE_BIN set."""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent
ROOT = BENCH.parent
FIXTURE = BENCH / "tests" / "fixture-results.json"
sys.path.insert(0, str(BENCH))  # so `pytest bench/tests` works without PYTHONPATH too


@pytest.fixture
def grove_bin() -> str:
    """The grove CLI under test (ctest passes it as GROVE_BIN); tests that need it skip without it."""
    path = os.environ.get("GROVE_BIN")
    if not path or not Path(path).exists():
        pytest.skip("GROVE_BIN is not set (ctest sets it)")
    return str(Path(path).resolve())


@pytest.fixture
def fixture_doc() -> dict:
    import json

    with open(FIXTURE) as f:
        return json.load(f)
