"""The design-model seam: controllers take any DesignModel, the paper's is the default."""

from dataclasses import dataclass, field

import numpy as np
import pytest

from vaisdc_mj.controllers import make_controller
from vaisdc_mj.controllers.base import Observation
from vaisdc_mj.controllers.horizon_model import HorizonModel
from vaisdc_mj.model.design import DesignModel, PaperDesignModel, design_model
from vaisdc_mj.model.design_files import DESIGN_MODELS
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.model.params import ModelParams


@dataclass(frozen=True)
class GenericPaper(DesignModel):
    """The paper's continuous model only: ZOH by expm, no series (a stand-in for data)."""

    params: ModelParams = field(default_factory=ModelParams)
    kind = "generic"

    def continuous(self, f):
        return PaperDesignModel(self.params).continuous(f)


@dataclass(frozen=True)
class Dense(GenericPaper):
    """A model whose theta feeds x' directly: outside the kernels' structure."""

    def continuous(self, f):
        A, B = super().continuous(f)
        A = A.copy()
        A[1, 0] = 0.3
        return A, B


def test_the_default_is_the_paper_model():
    m = design_model(None)
    assert isinstance(m, PaperDesignModel) and m.params == ModelParams()
    assert design_model(ModelParams(M=2.0)).params.M == 2.0
    assert "paper" in DESIGN_MODELS
    with pytest.raises(ConfigError, match="neither"):
        design_model("paper")


def test_paper_zoh_equals_the_generic_expm():
    paper, generic = PaperDesignModel(), GenericPaper()
    for f in (0.3, 2.0, 15.0):
        for a, b in zip(paper.discrete(f, 0.02), generic.discrete(f, 0.02), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("name", ["lqr", "mpc", "mpc-literal", "mpc-scipy", "pid"])
def test_controllers_designed_on_a_generic_model_act_as_on_the_paper_model(name):
    over = {"formulation": "sparse"} if name == "mpc-literal" else None
    a = make_controller(name, PaperDesignModel(), 0.02, over)
    b = make_controller(name, GenericPaper(), 0.02, over)
    # OSQP and the Riccati tables agree to 2e-4 N; scipy's minimiser stops at about 1e-3 N.
    tol = 1e-3 if name == "mpc-scipy" else 2e-4
    rng = np.random.default_rng(0)
    for _ in range(10):
        z = rng.normal(0.0, [0.05, 0.1, 0.1, 0.3])
        f = float(rng.uniform(0.5, 8.0))
        obs = Observation(t=0.0, z=z, f_measured=f)
        ua, _ = a(obs)
        ub, _ = b(obs)
        assert ub == pytest.approx(ua, abs=tol)


def test_a_model_outside_the_kernel_structure_is_refused():
    with pytest.raises(ConfigError, match="AD_PATTERN"):
        HorizonModel(Dense(), 0.02)


def test_make_controller_takes_a_design_model_and_refuses_parameters():
    with pytest.raises(ConfigError, match=r"is a ModelParams; expected a DesignModel"):
        make_controller("lqr", ModelParams(), 0.02)
    assert make_controller("lqr", PaperDesignModel(ModelParams()), 0.02).name == "lqr"


def test_a_design_file_is_read_once_per_version_through_the_registry(tmp_path, monkeypatch):
    import os

    from vaisdc_mj.model import design_files as dm
    from vaisdc_mj.model.design import TabulatedDesignModel

    model = TabulatedDesignModel(
        np.array([1.0, 2.0]), np.stack([np.eye(4)] * 2), np.ones((2, 4)), 0.02
    )
    path = dm.save_design_model(model, tmp_path / "m.json")
    reads = []
    entry = DESIGN_MODELS["identified"]
    monkeypatch.setitem(
        DESIGN_MODELS,
        "identified",
        dm.DesignEntry(
            entry.description, read=lambda doc, p: reads.append(p) or entry.read(doc, p)
        ),
    )
    dm._load_cached.cache_clear()
    a, b = dm.load_design_model(path), dm.load_design_model(str(path))
    assert a is b and reads == [str(path)]  # one parse, through the registry's reader
    assert a.source == str(path) and a.kind == "identified"
    with pytest.raises(ValueError):
        a.Ad[0, 0, 0] = 5.0  # shared by every run: read-only
    st = os.stat(path)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # a new version of the file
    assert dm.load_design_model(path) is not a and len(reads) == 2
    dm._load_cached.cache_clear()
