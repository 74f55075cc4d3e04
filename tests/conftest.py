# The simulation layer first: it chooses the off-screen GL backend (MUJOCO_GL) before any
# test module imports mujoco, which picks its GL context class on import.
import vaisdc_mj.sim  # noqa: F401, I001

import numpy as np
import pytest

from vaisdc_mj.model.params import ModelParams


@pytest.fixture
def params() -> ModelParams:
    return ModelParams()


@pytest.fixture(autouse=True)
def _numpy_errors_left_unchanged():
    before = np.geterr()
    yield
    assert np.geterr() == before
