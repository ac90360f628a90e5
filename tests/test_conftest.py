"""The shared-data fixture fails (never skips) when ../shared/data is missing."""

from __future__ import annotations

import pytest

from tests.conftest import require_shared_data


def test_missing_shared_data_fails_not_skips(tmp_path) -> None:
    with pytest.raises(pytest.fail.Exception, match="shared data folder not found"):
        require_shared_data(tmp_path / "nowhere")
    assert require_shared_data(tmp_path) == tmp_path
