import pytest

from cpod_common import scenarios


@pytest.fixture(scope="session")
def t_junction():
    return scenarios.load("t_junction")


@pytest.fixture(scope="session")
def single_lane():
    return scenarios.load("single_lane")
