import numpy as np
import pytest

from vaisdc_mj.controllers.base import ControlInfo, Controller, Observation
from vaisdc_mj.model.design import PaperDesignModel
from vaisdc_mj.sim.plants import PaperPlant
from vaisdc_mj.sim.scenarios import ConstantForce, Scenario
from vaisdc_mj.sim.simulation import simulate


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


def test_one_loop_over_mixed_groups_equals_each_episode_alone(params):
    """Several episodes in one `ClosedLoop` on the paper plant, each stepped by its own
    plant: LQR and PID groups (batch laws), an MPC and a spy called alone, noise and a
    delay on some, one episode whose state turns NaN (its controller's own error ends
    it, the rest of its group runs on). Each equals `simulate` of that episode alone."""
    from vaisdc_mj.controllers import make_controller
    from vaisdc_mj.sim.simulation import ClosedLoop

    sc = Scenario(
        name="s",
        force=ConstantForce(2.0),
        initial_state=(0.0, 0.05, 0.0, 0.0),
        duration=0.6,
        dt=0.02,
    )
    noisy = Scenario(
        name="n",
        force=ConstantForce(3.0),
        initial_state=(0.0, -0.04, 0.0, 0.0),
        duration=0.4,
        dt=0.02,
        sensor_noise=(0.0, 0.01, 0.0, 0.1),
        seed=5,
        input_delay=2,
    )
    names = ["lqr", "pid", "lqr", "mpc", "pid", "lqr"]
    scens = [sc, sc, noisy, sc, noisy, sc]

    def build():
        cs = [make_controller(nm, PaperDesignModel(params), 0.02) for nm in names]
        return cs + [_Spy()], scens + [sc]

    cs, ss = build()
    plants = [PaperPlant(params) for _ in ss]
    loop = ClosedLoop(cs, ss, plants[0].input_limits)
    assert len(loop.laws) == 2  # one LQR group, one PID group
    for i, (pl, s) in enumerate(zip(plants, ss, strict=True)):
        loop.start(i, pl.reset(s))
    period = 0
    while (cmd := loop.command()) is not None:
        ids, u = cmd
        period += 1
        states = [plants[i].step(float(ui)) for i, ui in zip(ids, u, strict=True)]
        z = np.array([s.z for s in states])
        if period == 5:
            z[list(ids).index(5)] = np.nan  # episode 5's plant "fails" silently
        loop.record(
            ids,
            np.array([s.t for s in states]),
            z,
            np.array([s.f_true for s in states]),
            np.array([s.f_measured for s in states]),
        )
    got = loop.results(plants[0].describe())
    assert got[5].termination.startswith("controller error at t=0.1: state [")
    assert got[5].n_steps == 5
    cs2, ss2 = build()
    for i in range(len(ss2)):
        if i == 5:
            continue
        want = simulate(PaperPlant(params), cs2[i], ss2[i])
        tr = got[i]
        assert tr.termination == want.termination == "completed"
        for field in ("t", "z", "f", "f_measured", "u", "u_command", "iterations"):
            assert np.array_equal(getattr(tr, field), getattr(want, field)), (i, field)
        assert list(tr.status) == list(want.status)
        assert (tr.plans is None) == (want.plans is None)


@pytest.mark.parametrize("name", ["lqr", "mpc"])
def test_a_non_finite_force_ends_its_episode_not_the_batch(params, name):
    """A NaN force reading in one episode of a group (its law reads the force) ends that
    episode with its controller's error; the others run on, each as it runs alone."""
    from vaisdc_mj.controllers import make_controller
    from vaisdc_mj.sim.simulation import ClosedLoop

    sc = Scenario(
        name="s",
        force=ConstantForce(2.0),
        initial_state=(0.0, 0.05, 0.0, 0.0),
        duration=0.3,
        dt=0.02,
    )
    plants = [PaperPlant(params) for _ in range(3)]
    loop = ClosedLoop(
        [make_controller(name, PaperDesignModel(params), 0.02) for _ in plants],
        [sc] * 3,
        plants[0].input_limits,
    )
    assert len(loop.laws) == 1
    for i, pl in enumerate(plants):
        loop.start(i, pl.reset(sc))
    while (cmd := loop.command()) is not None:
        ids, u = cmd
        states = [plants[i].step(float(ui)) for i, ui in zip(ids, u, strict=True)]
        fm = np.array([s.f_measured for s in states])
        if loop.period == 4:
            fm[1] = np.nan  # episode 1's touch sensor reads NaN
        loop.record(
            ids,
            np.array([s.t for s in states]),
            np.array([s.z for s in states]),
            np.array([s.f_true for s in states]),
            fm,
        )
    got = loop.results(plants[0].describe())
    assert got[1].termination.startswith("controller error at t=0.1: measured force nan")
    assert got[1].n_steps == 5
    want = simulate(PaperPlant(params), make_controller(name, PaperDesignModel(params), 0.02), sc)
    for i in (0, 2):
        assert got[i].termination == "completed"
        assert np.array_equal(got[i].z, want.z) and np.array_equal(got[i].u, want.u)


def test_on_step_sees_this_periods_report(params):
    """The ``on_step`` hook's `ControlInfo` is the period's own: status, iterations,
    solve time and the plan the controller returned for that period (the VAE dataset
    keeps the plans of solved steps)."""
    from vaisdc_mj.controllers import make_controller

    sc = Scenario(
        name="s",
        force=ConstantForce(2.0),
        initial_state=(0.0, 0.02, 0.0, 0.0),
        duration=0.4,
        dt=0.02,
    )
    seen = []
    tr = simulate(
        PaperPlant(params),
        make_controller("mpc", PaperDesignModel(params), 0.02),
        sc,
        on_step=lambda st: seen.append((st.k, st.info)),
    )
    assert [k for k, _ in seen] == list(range(tr.n_steps))
    assert [i.status for _, i in seen] == list(tr.status)
    assert [i.iterations for _, i in seen] == list(tr.iterations)
    assert [i.solve_time for _, i in seen] == list(tr.solve_time)
    for k, info in seen:
        assert np.array_equal(info.plan, tr.plans[k])
    assert len({i.plan.tobytes() for _, i in seen}) == len(seen)  # each period its own plan


def test_the_loop_refuses_a_record_that_skips_a_running_episode(params):
    from vaisdc_mj.controllers import make_controller
    from vaisdc_mj.sim.simulation import ClosedLoop

    sc = Scenario(name="s", force=ConstantForce(2.0), duration=0.1, dt=0.02)
    plants = [PaperPlant(params) for _ in range(3)]
    loop = ClosedLoop(
        [make_controller("lqr", PaperDesignModel(params), 0.02) for _ in plants],
        [sc] * 3,
        plants[0].input_limits,
    )
    for i, pl in enumerate(plants):
        loop.start(i, pl.reset(sc))
    ids, u = loop.command()
    assert ids.tolist() == [0, 1, 2] and u.shape == (3,)
    states = [pl.step(float(v)) for pl, v in zip(plants, u, strict=True)]
    with pytest.raises(ValueError, match="record of 2 episodes; 3 are running"):
        loop.record(
            ids[:2],
            np.array([s.t for s in states[:2]]),
            np.array([s.z for s in states[:2]]),
            2.0,
            2.0,
        )
    loop.end(2, "stopped by the caller")  # ending it first makes the record valid
    loop.record(
        ids[:2], np.array([s.t for s in states[:2]]), np.array([s.z for s in states[:2]]), 2.0, 2.0
    )
    trs = loop.results({})
    assert [tr.n_steps for tr in trs] == [1, 1, 0]
    assert trs[2].termination == "stopped by the caller"
