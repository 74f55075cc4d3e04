import numpy as np

from controllers.base import ControlInfo, Controller, Observation
from vaisdc_mj.plants import PaperPlant
from vaisdc_mj.scenarios import ConstantForce, Scenario
from vaisdc_mj.simulation import simulate


class _NaNAfter(Controller):
    def __init__(self, k):
        self.k = k

    def reset(self):
        self.n = 0

    def __call__(self, obs):
        self.n += 1
        return (float("nan") if self.n > self.k else 0.0), ControlInfo()


class _Huge(Controller):
    def reset(self):
        pass

    def __call__(self, obs):
        return 1e12, ControlInfo()


class _Spy(Controller):
    preview_steps = 3

    def reset(self):
        self.seen = []

    def __call__(self, obs: Observation):
        self.seen.append(obs)
        return 0.0, ControlInfo()


SC = Scenario(force=ConstantForce(1.0), initial_state=(0.0, 0.05, 0.0, 0.0), duration=1.0)


def test_nan_input_ends_the_run_and_keeps_what_was_computed(params):
    tr = simulate(PaperPlant(params), _NaNAfter(10), SC)
    assert not tr.completed and "u=nan" in tr.termination
    assert tr.n_steps == 10 and tr.z.shape == (11, 4)
    assert np.all(np.isfinite(tr.z))


def test_divergence_is_detected(params):
    tr = simulate(PaperPlant(params), _Huge(), SC)
    # Either the state blows past the divergence limit or the integrator gives up: both
    # end the run early with the reason recorded.
    assert not tr.completed
    assert "diverged" in tr.termination or "dop853 failed" in tr.termination
    assert np.all(np.isfinite(tr.z))


def test_observation_and_preview(params):
    spy = _Spy()
    simulate(PaperPlant(params), spy, SC)
    assert len(spy.seen) == SC.n_steps
    o = spy.seen[5]
    assert o.t == 5 * SC.dt and o.f_measured == 1.0
    np.testing.assert_array_equal(o.f_preview, [1.0, 1.0, 1.0])


def test_trajectory_saves(tmp_path, params):
    tr = simulate(PaperPlant(params), _NaNAfter(1000), SC)
    tr.save(tmp_path / "t.npz")
    d = np.load(tmp_path / "t.npz")
    np.testing.assert_array_equal(d["z"], tr.z)
