# The tests run as the command line does: one BLAS thread, set before numpy loads.
from vaisdc_mj.model.threads import limit_blas_threads  # noqa: I001

limit_blas_threads()

# The simulation layer first: it chooses the off-screen GL backend (MUJOCO_GL) before any
# test module imports mujoco, which picks its GL context class on import.
import vaisdc_mj.sim  # noqa: F401, E402, I001

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from vaisdc_mj.model.params import ModelParams  # noqa: E402


@pytest.fixture
def params() -> ModelParams:
    return ModelParams()


@pytest.fixture(autouse=True)
def _numpy_errors_left_unchanged():
    before = np.geterr()
    yield
    assert np.geterr() == before
