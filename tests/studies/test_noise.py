"""The filter's noise identified by maximum likelihood: it recovers a known noise, and the
identified noise is what a filter asking for it runs with."""

import numpy as np
import pytest

from vaisdc_mj.controllers.kalman import KalmanFilter, KalmanSettings
from vaisdc_mj.model.design import PaperDesignModel, TabulatedDesignModel
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.studies.designing.noise import fit_noise, with_noise

DT = 0.02


def _tabulated():
    paper = PaperDesignModel()
    forces = np.array([0.5, 2.0, 8.0, 40.0])
    Ad, Bd = paper.discrete_batch(forces, DT)
    return TabulatedDesignModel(forces, Ad, Bd, DT, meta={"source": "test"})


def _data(model, settings, q, r, n, seed):
    # The design model itself at a force that moves, with the assumed noise scaled by q
    # (process) and r (measurement): the truth the fit must find.
    rng = np.random.default_rng(seed)
    H, Q, R = settings.matrices(model)
    Q, R = q**2 * Q, r**2 * R
    K = np.array([-11.5, -283.0, -40.0, -44.5])  # (a stabilising gain keeps x bounded)
    x, ys, us = np.zeros(4), [], []
    fs = 2.0 + 0.5 * np.sin(np.arange(n) * DT)
    for k in range(n):
        ys.append(H @ x + rng.multivariate_normal(np.zeros(len(H)), R))
        us.append(float(-K @ x + rng.uniform(-0.05, 0.05)))
        A, B = model.discrete(fs[k], DT)
        x = A @ x + B[:, 0] * us[-1] + rng.multivariate_normal(np.zeros(4), Q)
    return np.array(ys), fs, np.array(us)


@pytest.mark.parametrize("q, r", [(3.0, 1.0), (0.3, 2.0)])
def test_the_fit_recovers_the_noise_the_data_were_made_with(q, r):
    model, base = _tabulated(), KalmanSettings(steady=False)  # (the exact likelihood)
    y, f, u = _data(model, base, q, r, 1500, seed=4)
    fit = fit_noise(model, DT, base, y, f, u)
    # 1500 samples of 2 sensors: the scales within 5% and 10% (r is seen directly, q
    # through the filter's dynamics; measured 1-3% on 2000), the likelihood at the fit
    # at or below the assumed one's.
    assert fit["r"] == pytest.approx(r, rel=0.05) and fit["q"] == pytest.approx(q, rel=0.1)
    assert fit["nll"] <= fit["nll_assumed"] and not fit["at_range_end"]
    assert fit["measurement_std"] == pytest.approx([fit["r"] * v for v in base.measurement_std])


def test_a_filter_asking_for_identified_noise_runs_with_the_models_fit():
    model, base = _tabulated(), KalmanSettings()
    with pytest.raises(ConfigError, match=r"no identified noise for the sensors encoder,chord"):
        KalmanFilter(model, DT, KalmanSettings(noise="identified"))
    with pytest.raises(ConfigError, match="kalman.noise"):
        KalmanSettings(noise="guessed")
    y, f, u = _data(model, base, 0.5, 1.5, 600, seed=1)
    fit = fit_noise(model, DT, base, y, f, u)
    tagged = with_noise(model, [fit], {"seed": 1})
    kf = KalmanFilter(tagged, DT, KalmanSettings(noise="identified"))
    assert kf.settings.process_std == tuple(fit["process_std"])
    np.testing.assert_allclose(np.sqrt(np.diag(kf.Rn)), fit["measurement_std"], rtol=1e-15)
    assert tagged.meta["noise"]["seed"] == 1 and model.meta == {"source": "test"}
