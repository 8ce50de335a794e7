"""The evaluation tests never touch the user's results cache: each test gets its own file."""

import pytest

from harvestbot.eval.cache import CACHE_ENV


@pytest.fixture(autouse=True)
def _own_results_cache(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "eval-trials.sqlite"))
