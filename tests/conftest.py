"""Shared test fixtures: paths to the real-data fixtures in ../shared/data.

``../shared/`` beside the repository is part of the repo's contract (README: real data,
reference graphs); a missing folder is an error, not a skip, so a broken checkout cannot pass
the end-to-end and real-mesh tests by skipping them. ``OWP_SHARED_DATA`` points elsewhere.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("OWP_SHARED_DATA", REPO.parent / "shared" / "data"))


def require_shared_data(path: Path = SHARED_DATA) -> Path:
    """``path`` if it is a folder, else fail the test with what is missing and how to fix it."""
    if not path.is_dir():
        pytest.fail(f"shared data folder not found: {path} (the repository expects ../shared/data beside it; "
                    f"set OWP_SHARED_DATA to its location)", pytrace=False)
    return path


@pytest.fixture(scope="session")
def shared_data() -> Path:
    return require_shared_data()
