import numpy as np
import pytest

from vaisdc_mj.params import ModelParams


@pytest.fixture
def params() -> ModelParams:
    return ModelParams()


@pytest.fixture(autouse=True)
def _numpy_errors_left_unchanged():
    before = np.geterr()
    yield
    assert np.geterr() == before
