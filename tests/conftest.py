import pytest

from cpod_common import cpod_kernels, scenarios


@pytest.fixture(scope="session", autouse=True)
def compiled_planner():
    """Compile the planner's kernels (or load numba's cache) before any test starts a service process, so no
    ego pays a first compile inside a run's start-up timeout."""
    cpod_kernels.warm_up()


@pytest.fixture(scope="session")
def t_junction():
    return scenarios.load("t_junction")


@pytest.fixture(scope="session")
def single_lane():
    return scenarios.load("single_lane")
