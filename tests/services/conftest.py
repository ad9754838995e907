import pytest

from .support import RunCache


@pytest.fixture(scope="session")
def runs(tmp_path_factory):
    """Full runs, each made once per session: ``runs.get(scenario, mode, seed, in_process)``."""
    return RunCache(tmp_path_factory.mktemp("runs"))
