"""Reliability tests write one JSON record per case; bench/reliability_table.py renders docs/reliability.md.

Records go to $VLMIMIC_RELIABILITY_CASES when set (the renderer sets it), else to a pytest temp folder.
A record is written only after the test's assertions held, so every row of the table is backed by a
passing, named test.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest

CASES_ENV = "VLMIMIC_RELIABILITY_CASES"


@pytest.fixture(scope="session")
def case_dir(tmp_path_factory) -> Path:
    folder = os.environ.get(CASES_ENV)
    path = Path(folder) if folder else tmp_path_factory.mktemp("reliability_cases")
    path.mkdir(parents=True, exist_ok=True)
    return path


@pytest.fixture
def record_case(case_dir, request):
    """record_case(area, attempted, observed): one row of the reliability table."""

    def record(area: str, attempted: str, observed: str) -> None:
        test = request.node.nodeid
        name = hashlib.sha1(f"{test}|{attempted}".encode()).hexdigest()[:16]
        document = {"area": area, "attempted": attempted, "observed": " ".join(str(observed).split()),
                    "test": test}
        (case_dir / f"{name}.json").write_text(json.dumps(document, sort_keys=True))

    return record
