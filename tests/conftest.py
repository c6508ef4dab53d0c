import math

import pytest

from pamcore.plant import default_plant, nominal_model


@pytest.fixture(scope="session")
def model():
    return nominal_model()


@pytest.fixture(scope="session")
def plant():
    return default_plant()


def deg(x: float) -> float:
    return math.radians(x)
