"""Sensor channels: the base-moment sensor against beam theory, the per-channel sensor
models, and the Kalman filter reading an identified model's base-moment row."""

import json
import math

import mujoco
import numpy as np
import pytest

from vaisdc_mj.controllers import make_controller
from vaisdc_mj.controllers.base import Observation
from vaisdc_mj.controllers.kalman import KalmanFilter, KalmanSettings
from vaisdc_mj.model.design import PaperDesignModel, TabulatedDesignModel
from vaisdc_mj.model.design_files import load_design_model, save_design_model
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.batch import simulate_batch
from vaisdc_mj.sim.plants.mujoco_model import ChainSettings
from vaisdc_mj.sim.plants.mujoco_plant import MujocoPlant
from vaisdc_mj.sim.scenarios import ConstantForce, Scenario, get_scenario, scenario_from_mapping
from vaisdc_mj.sim.sensors import CHANNELS, SensorBank, SensorModel
from vaisdc_mj.sim.simulation import simulate
from vaisdc_mj.studies.designing.identify import IdentifySettings, identify

DT = 0.02
EI, L = 0.25, 0.5  # the MJCF's bending stiffness and tool length (models/soft_tool)


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    settings = ChainSettings(segments=10)
    model = identify(lambda: MujocoPlant(settings), IdentifySettings())
    path = save_design_model(model, tmp_path_factory.mktemp("idf") / "model.json")
    return load_design_model(path)


def test_the_base_moment_balances_the_tissue_force_in_a_static_buckled_state():
    # Above the buckling load (2.46 N) the clamped chain settles into a bent static shape
    # under the axial tissue force f. The tool's moment balance about its base hinge then
    # gives the bending moment there as f times the tip's lateral offset from the base,
    # computed here from the tip's position sensor, independent of the torque sensor.
    for f in (2.8, 3.5):
        plant = MujocoPlant(ChainSettings(segments=10))
        m, d = plant.model, plant.data
        tip = m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, "tip_pos")]
        sc = Scenario(
            force=ConstantForce(value=f), initial_state=(0.0, 0.05, 0.0, 0.0), duration=60.0
        )
        state = plant.reset(sc)
        for _ in range(2500):
            state = plant.step(0.0)
        offset = float(d.sensordata[tip] - d.qpos[plant.layout.slider_q])
        assert abs(state.z[1]) > 0.5  # (really bent)
        assert state.base_moment == pytest.approx(state.f_measured * offset, rel=0.01)


def test_the_identified_base_moment_row_is_the_beam_columns_stiffness(identified):
    # A cantilever under an axial compression f and a lateral tip load P (the beam-column
    # solution) has tip deflection delta = P (tan kL - kL) / (f k), k = sqrt(f / EI), and
    # base moment M = P L + f delta; with the chord angle theta = delta / L,
    # M / theta = L^2 f k / (tan kL - kL) + f L (3 EI / L at f -> 0). The identified row's
    # theta entry, fitted from dynamic bursts, must match it below the buckling load.
    for f in (0.5, 1.0, 2.0):
        k = math.sqrt(f / EI)
        beam = L**2 * f * k / (math.tan(k * L) - k * L) + f * L
        row = identified.output_row("base-moment", f)
        assert row[0] == row[2] == 0.0
        assert row[1] == pytest.approx(beam, rel=0.02)
    fits = identified.meta["fit"]
    # The static rows cannot hold what the 4-state model leaves out: the chain's higher
    # modes, overdamped by the stiffness-proportional damping, creep back with time constant
    # beta (13 ms). Measured 0.013 at 0.5 N to 0.11 at 4 N (0.05 at most with the armature).
    assert all(fit["outputs"]["base-moment"]["holdout_normalised_residual"] < 0.15 for fit in fits)
    # The paper plant's pinned link carries no moment: its model has no such row.
    assert PaperDesignModel().output_row("base-moment", 1.0) is None


def test_sensor_models_bias_quantise_delay_and_hold_their_channel():
    bank = SensorBank(
        {
            "encoder": SensorModel(bias=1e-3, quantum=1e-3),
            "chord": SensorModel(delay=2),
            "base-moment": SensorModel(rate_hz=12.5),
            "touch": SensorModel(std=0.1),
        },
        dt=DT,
        seed=4,
    )
    signals = np.column_stack(
        [np.linspace(0, 0.01, 40), np.arange(40.0), np.arange(40.0), np.full(40, 2.0)]
    )
    out = [bank.read(s) for s in signals]
    y = np.array([o[0] for o in out])
    fresh = np.array([o[1] for o in out])
    q = np.floor((signals[:, 0] + 1e-3) / 1e-3 + 0.5) * 1e-3
    np.testing.assert_allclose(y[:, 0], q, atol=1e-15)
    assert y[2:, 1].tolist() == signals[:-2, 1].tolist() and y[:2, 1].tolist() == [0.0, 0.0]
    # 12.5 Hz at 50 Hz: a sample every 4th period, held in between, flagged as not fresh.
    assert y[:, 2].tolist() == [4.0 * (k // 4) for k in range(40)]
    assert fresh[:, 2].tolist() == [k % 4 == 0 for k in range(40)] and fresh[:, [0, 1, 3]].all()
    assert (
        np.std(y[:, 3] - 2.0) == pytest.approx(0.1, rel=0.35) and abs(np.mean(y[:, 3]) - 2) < 0.06
    )
    for bad, word in [
        ({"gyro": {}}, "unknown channel"),
        ({"touch": {"std": -1.0}}, "std=-1.0"),
        ({"chord": {"delay": 0.5}}, "delay=0.5"),
        ({"chord": {"bias": math.nan}}, "bias"),
        ({"encoder": {"rate_hz": 30.0}}, "rate_hz=30.0"),
        ({"encoder": {"quantum": "x"}}, "quantum"),
    ]:
        with pytest.raises(ConfigError, match=word):
            scenario_from_mapping({"preset": "runout", "sensors": bad})


def test_the_closed_loop_reads_channels_through_their_models_single_and_batched(identified):
    # Readings recorded per step obey their models; a batch's episodes, whose estimating
    # controllers run as one group law, equal one-at-a-time runs bit for bit; the LQG on
    # encoder and base moment holds the clamped chain.
    from vaisdc_mj.controllers.estimated import EstimatedLaw
    from vaisdc_mj.sim.simulation import _batch_laws

    models = (
        ("encoder", SensorModel(delay=3)),
        ("base-moment", SensorModel(std=1e-3, rate_hz=25.0)),
    )
    scs = [get_scenario("runout", seed=s) for s in (2, 5)]
    scs = [type(sc)(**{**sc.__dict__, "sensors": models}) for sc in scs]
    settings = ChainSettings(segments=10)
    opts = {"kalman": {"sensors": ["encoder", "base-moment"]}}

    def lqg():
        return make_controller("lqg", identified, DT, opts)

    one = [simulate(MujocoPlant(settings), lqg(), sc) for sc in scs]
    tr = one[0]
    assert tr.completed and tr.readings.shape == (tr.n_steps, len(CHANNELS))
    assert tr.readings[3:, 0].tolist() == tr.z[:-4, 0].tolist()  # the encoder, 3 periods late
    assert tr.readings[1::2, 2].tolist() == tr.readings[0:-1:2, 2].tolist()  # held at 25 Hz
    assert all(np.max(np.abs(t.z[-50:, 1])) < 0.05 for t in one)
    group = [lqg(), lqg(), make_controller("lqr", identified, DT)]
    laws = _batch_laws(group)[0]
    assert len(laws) == 1 and isinstance(laws[0], EstimatedLaw)
    batch = simulate_batch(settings, group, [scs[0], scs[1], scs[0]])
    for a, b in zip(one, batch, strict=False):
        assert a.z.tobytes() == b.z.tobytes() and a.u.tobytes() == b.u.tobytes()
        assert a.readings.tobytes() == b.readings.tobytes()
    # The full-state LQR reads no channel but its scenario's models are still recorded.
    assert batch[2].readings is not None


def test_the_filter_reads_a_force_dependent_output_row_as_a_textbook_filter_does(identified):
    # At a constant force the steady filter's gain is the dual DARE's with H = the rows at
    # that force, and the filter's estimates equal the textbook recursion's with that gain.
    import scipy.linalg

    f = identified.forces[1] * 0.7 + identified.forces[2] * 0.3
    s = KalmanSettings(sensors=("encoder", "base-moment"), steady=False)
    kf = KalmanFilter(identified, DT, s)
    H, Q, R = s.matrices(identified, f)
    assert H[1].tolist() == identified.output_row("base-moment", f).tolist()
    A, B = identified.discrete(f, DT)
    rng = np.random.default_rng(1)
    ys = rng.normal(0.0, 1.0, (400, 2)) * [1e-4, 1e-3]
    us = rng.uniform(-1.0, 1.0, 400)
    kf.reset(ys[0], f)
    z, P = kf.z.copy(), kf.P.copy()
    ours = [kf.update(y, f, u) for y, u in zip(ys[1:], us[:-1], strict=True)]
    for y, u, mine in zip(ys[1:], us[:-1], ours, strict=True):
        zp, Pp = A @ z + B[:, 0] * u, A @ P @ A.T + Q
        K = Pp @ H.T @ np.linalg.inv(H @ Pp @ H.T + R)
        z, P = zp + K @ (y - H @ zp), (np.eye(4) - K @ H) @ Pp
        np.testing.assert_allclose(mine, z, rtol=0, atol=1e-9 * max(np.abs(z).max(), 1e-12))
    P = scipy.linalg.solve_discrete_are(A.T, H.T, Q, R)
    np.testing.assert_allclose(K, P @ H.T @ np.linalg.inv(H @ P @ H.T + R), rtol=1e-6)
    # A stale sample (a slower sensor) is not used again: only the fresh row corrects.
    kf.reset(ys[0], f)
    z0 = kf.z.copy()
    est = kf.update(ys[1], f, us[0], fresh=np.array([True, False]))
    zp, Pp = A @ z0 + B[:, 0] * us[0], A @ kf_P0(identified, s, ys[0], f) @ A.T + Q
    h, r = H[:1], R[:1, :1]
    K = Pp @ h.T @ np.linalg.inv(h @ Pp @ h.T + r)
    np.testing.assert_allclose(est, zp + K @ (ys[1][:1] - h @ zp), rtol=0, atol=1e-12)


def kf_P0(model, s, y, f):
    kf = KalmanFilter(model, DT, s)
    kf.reset(y, f)
    return kf.P


def test_a_sensor_the_model_cannot_express_is_a_one_line_error(tmp_path, capsys, identified):
    from vaisdc_mj.cli import main

    with pytest.raises(ConfigError, match="no output row for the base-moment sensor"):
        KalmanFilter(PaperDesignModel(), DT, KalmanSettings(sensors=("encoder", "base-moment")))
    with pytest.raises(ConfigError, match="touch measures the force"):
        KalmanSettings(sensors=("touch",))
    bad = tmp_path / "bad"
    for sensors, word in [("encoder,base-moment", "no output row"), ("touch", "touch measures")]:
        args = [
            "compare",
            "--plant",
            "mujoco",
            "--segments",
            "3",
            "--controllers",
            "lqr,lqg",
            "--sensors",
            sensors,
            "--out",
            str(bad),
        ]
        assert main(args) == 2
        err = capsys.readouterr().err
        assert word in err and len(err.strip().splitlines()) == 1 and not bad.exists()
    model = tmp_path / "m.json"
    save_design_model(identified, model)
    out = tmp_path / "ok"
    args = [
        "compare",
        "--plant",
        "mujoco",
        "--segments",
        "10",
        "--scenario",
        "runout",
        "--controllers",
        "lqr,lqg,mpc-kf",
        "--sensors",
        "encoder,touch,base-moment",
        "--design-model",
        str(model),
        "--no-figures",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    m = json.loads((out / "metrics.json").read_text())["controllers"]
    assert m["lqg"]["estimation"]["sensors"] == ["encoder", "base-moment"]
    assert m["lqg"]["stable"] and m["mpc-kf"]["stable"]
    # The file keeps the rows: a model without them is a tabulated model with no outputs.
    assert isinstance(load_design_model(model), TabulatedDesignModel)
    assert load_design_model(model).outputs["base-moment"].shape == (6, 4)


def test_the_observability_report_flags_the_sets_that_never_see_the_base(identified):
    # Neither the chord nor the base moment depends on where the base is (translation
    # invariance), so without the encoder x is unobservable at every force; with it,
    # every slow mode shows, and more sensors show it more.
    from vaisdc_mj.studies.designing.linearize import observability_report

    maps = [
        (
            float(f),
            A,
            {n: identified.output_row(n, float(f)) for n in ("encoder", "chord", "base-moment")},
        )
        for f, A in zip(identified.forces, identified.Ad, strict=True)
    ]
    rep = observability_report(maps)
    forces = [float(f) for f in identified.forces]
    for k in ("chord", "base-moment", "chord, base-moment"):
        assert rep["unobservable"][k] == forces
    for k in ("encoder", "encoder, chord", "encoder, base-moment"):
        assert k not in rep["unobservable"] and min(rep["sets"][k]) > 0
    vis = rep["visibility"]
    assert all(a < b for a, b in zip(vis["encoder"], vis["encoder, base-moment"], strict=True))
    # The paper model has no base-moment row: its sets are left out, not reported as zero.
    paper = PaperDesignModel()
    rep = observability_report(
        [
            (
                1.0,
                paper.discrete(1.0, DT)[0],
                {
                    "encoder": paper.output_row("encoder", 1.0),
                    "chord": paper.output_row("chord", 1.0),
                },
            )
        ]
    )
    assert set(rep["sets"]) == {"encoder", "chord", "encoder, chord"}


@pytest.mark.parametrize("case", ["paper", "identified", "identified-slow", "mpc-kf"])
def test_the_estimating_law_equals_the_controllers_call_by_call(identified, case):
    # A group's law gives each row the input, estimate and innovation log its own
    # controller gives, bit for bit, with rows dropping out and coming back; with a slow
    # sensor some rows hold stale samples (the per-row partial correction).
    model = PaperDesignModel() if case in ("paper", "mpc-kf") else identified
    sensors = ["encoder", "chord"] if model is not identified else ["encoder", "base-moment"]
    name = "mpc-kf" if case == "mpc-kf" else "lqg"
    n = 5

    def make():
        return make_controller(name, model, DT, {"kalman": {"sensors": sensors}})

    group, alone = [make() for _ in range(n)], [make() for _ in range(n)]
    for c in group + alone:
        c.reset()
    assert len({c.batch_key() for c in group}) == 1
    law = group[0].batch_law(group)
    rng = np.random.default_rng(5)
    for k in range(60):
        rows = np.flatnonzero(rng.random(n) < 0.8)
        z = rng.normal(0.0, [0.02, 0.1, 0.1, 1.0], (rows.size, 4))
        y = np.column_stack([z[:, 0], z[:, 1], 1.4 * z[:, 1], np.full(rows.size, 2.0)])
        f = rng.uniform(0.3, 6.0, rows.size)
        fresh = np.ones((rows.size, 4), dtype=bool)
        if case == "identified-slow":
            fresh[:, 2] = rng.random(rows.size) < 0.5
        u = law(rows, y, f, fresh)
        rep = law.report()
        assert (rep is None) == (name == "lqg")
        for j, i in enumerate(rows):
            obs = Observation(k * DT, z[j], float(f[j]), y=y[j], y_fresh=fresh[j])
            ui, info = alone[i](obs)
            assert u[j] == ui, (case, k, i)
            if rep is not None:  # (the MPC's own report, row by row)
                assert (rep.iterations[j], rep.status[j]) == (info.iterations, info.status)
            assert group[i].estimate.tobytes() == alone[i].estimate.tobytes()
    for a, b in zip(group, alone, strict=True):
        assert len(a.filter.log) == len(b.filter.log)
        logs = zip(a.filter.log, b.filter.log, strict=True)
        assert all(x[1].tobytes() == y[1].tobytes() for x, y in logs)


def test_a_video_recording_keeps_the_estimate_beside_the_true_theta(identified):
    # (the frames draw it; this checks what they draw from, without a GL context)
    from vaisdc_mj.media.render import record

    rec = record(
        MujocoPlant(ChainSettings(segments=10)),
        make_controller("lqg-strain", identified, DT),
        get_scenario("runout"),
    )
    assert rec.theta_estimate is not None and rec.theta_estimate.shape == rec.theta.shape
    # Noise-free, it tracks: 0.013 rad off at the first reading (the identified rows do not
    # hold the higher modes' creep, time constant beta = 13 ms), within 0.005 from 0.2 s.
    err = np.abs(rec.theta_estimate - rec.theta)
    assert np.max(err) < 0.02 and np.max(err[10:]) < 0.006
    assert (
        record(
            MujocoPlant(ChainSettings(segments=2)),
            make_controller("lqr", PaperDesignModel(), DT),
            get_scenario("linear"),
        ).theta_estimate
        is None
    )


@pytest.fixture(scope="module")
def full_state(tmp_path_factory):
    from vaisdc_mj.studies.designing.linearize import force_grid, full_state_model

    plant = MujocoPlant(ChainSettings(segments=4))
    # (the scenarios' range and the buckling load among the nodes, as gap's oracle has it)
    model = full_state_model(plant, force_grid(plant, 0.25, 6.0, 13)[0])
    return load_design_model(save_design_model(model, tmp_path_factory.mktemp("fs") / "m.json"))


def test_the_filter_on_a_full_linearisation_is_a_textbook_filter(full_state):
    # The output-feedback oracle's filter: the plant's full state about its equilibrium,
    # read through C's rows (encoder, chord) and the base hinge's row, with the design
    # state's noise spread over the state (C+ Q C+'). At a constant force it equals the
    # textbook recursion, and its steady gain is the dual DARE's.
    import scipy.linalg

    from vaisdc_mj.controllers.kalman import process_noise

    f, n = 1.5, full_state.n_states
    s = KalmanSettings(sensors=("encoder", "base-moment"), steady=False)
    kf = KalmanFilter(full_state, DT, s)
    H, Q, R = s.matrices(full_state, f)
    assert H.shape == (2, n) and H[0].tolist() == full_state.C[0].tolist()
    np.testing.assert_allclose(Q, process_noise(full_state, s.process_std))
    A, B = full_state.discrete(f, DT)
    rng = np.random.default_rng(2)
    ys = rng.normal(0.0, 1.0, (300, 2)) * [1e-4, 1e-3]
    us = rng.uniform(-1.0, 1.0, 300)
    kf.reset(ys[0], f)
    z, P = kf.z.copy(), kf.P.copy()
    for y, u in zip(ys[1:], us[:-1], strict=True):
        mine = kf.update(y, f, u)
        zp, Pp = A @ z + B[:, 0] * u, A @ P @ A.T + Q
        K = Pp @ H.T @ np.linalg.inv(H @ Pp @ H.T + R)
        z, P = zp + K @ (y - H @ zp), (np.eye(n) - K @ H) @ Pp
        np.testing.assert_allclose(mine, z, rtol=0, atol=1e-9 * max(np.abs(z).max(), 1e-12))
    Pd = scipy.linalg.solve_discrete_are(A.T, H.T, Q, R)
    L = Pd @ H.T @ np.linalg.inv(H @ Pd @ H.T + R)
    steady = KalmanFilter(full_state, DT, KalmanSettings(sensors=("encoder", "base-moment")))
    np.testing.assert_allclose(steady.gain(f), L, rtol=0, atol=2e-3 * np.abs(L).max())  # (table)


def test_the_output_feedback_oracle_holds_the_chain_from_the_encoder_alone(full_state):
    # LQG on the plant's own full linearisation (the oracle's design, reading sensors):
    # its estimate tracks the true theta and it holds the chain as the full-state oracle.
    sc = get_scenario("runout")
    plant = MujocoPlant(ChainSettings(segments=4))
    ref = simulate(plant, make_controller("lqr", full_state, DT), sc)
    assert ref.completed and np.max(np.abs(ref.z[-50:, 1])) < 0.01
    for sensors in (["encoder"], ["encoder", "chord"]):
        c = make_controller("lqg", full_state, DT, {"kalman": {"sensors": sensors}})
        tr = simulate(MujocoPlant(ChainSettings(segments=4)), c, sc)
        assert tr.completed and np.max(np.abs(tr.z[-50:, 1])) < 0.01
        est = np.array(c.estimates)
        assert est.shape == (tr.n_steps, 4)  # (recorded as the design state)
        # (the encoder alone sees theta only through the base's motion: it converges in
        # seconds, from an estimate of 0 at the start)
        assert np.max(np.abs(est[250:, 1] - tr.z[250 : tr.n_steps, 1])) < 2e-3
        # (encoder alone: 0.248 against the full state's 0.224, 11% for its first seconds)
        iae = [float(np.sum(np.abs(t.z[:-1, 1])) * DT) for t in (tr, ref)]
        assert iae[0] == pytest.approx(iae[1], rel=0.15)
    for name in ("mpc-kf", "mpc"):
        with pytest.raises(ConfigError, match="needs a 4-state design model"):
            make_controller(name, full_state, DT)


def test_the_sensing_study_has_the_output_feedback_oracle(tmp_path, capsys):
    from vaisdc_mj.cli import main

    lin = tmp_path / "lin"
    assert (
        main(
            [
                "linearize",
                "--segments",
                "2",
                "--forces",
                "0.25,6",
                "--grid",
                "9",
                "--save-model",
                "--out",
                str(lin),
            ]
        )
        == 0
    )
    capsys.readouterr()
    bad = tmp_path / "bad"
    args = ["sensing", "--segments", "2", "--seeds", "2", "--scenario", "linear", "--workers", "1"]
    ident = tmp_path / "id"
    assert main(["identify", "--segments", "2", "--grid", "0", "--out", str(ident)]) == 0
    capsys.readouterr()
    assert main([*args, "--oracle", str(ident / "design_model.json"), "--out", str(bad)]) == 2
    assert "expected a full-state one" in capsys.readouterr().err and not bad.exists()
    out = tmp_path / "s"
    assert main([*args, "--oracle", str(lin / "full_state_model.json"), "--out", str(out)]) == 0
    rec = json.loads((out / "sensing.json").read_text())
    rows = {r["sensing"]: r for r in rec["rows"] if r["design"] == "oracle"}
    # (N = 2 has no middle curvature station: the set of all three is left out)
    assert set(rows) == {
        "full state (x noise-free)",
        "encoder",
        "encoder, base-moment",
        "encoder, curvature-1",
        "encoder, chord",
        "encoder, chord, base-moment",
    }
    assert rows["full state (x noise-free)"]["unstable"] == 0
    assert rows["encoder, chord"]["over_full_state"] < 1.5 and "oracle" in rec["smallest_enough"]


def test_the_linearisation_is_a_line_in_the_force_on_the_axial_rung_only():
    # gap's stability grid interpolates the axial rung's linearisation from its ends
    # (checked inside, at two interior forces); the fixed rung's is no line (friction).
    from vaisdc_mj.studies.designing.linearize import affine_family, linearize_plant

    axial = MujocoPlant(ChainSettings(segments=4))
    line = affine_family(axial, 0.5, 4.0)
    assert line is not None
    for f in (0.9, 2.6, 3.7):
        direct = linearize_plant(axial, f, stepped=False)
        np.testing.assert_allclose(line(f).A, direct.A, rtol=0, atol=1e-9 * np.abs(direct.A).max())
    assert affine_family(MujocoPlant(ChainSettings(segments=4, tissue="fixed")), 0.5, 4.0) is None


def test_a_suite_task_offers_the_base_moment_batched_as_one_at_a_time(identified):
    # evaluate runs the LQG on the encoder and the base moment on a dm_control-style task:
    # batched (its group law) and one episode at a time through the environment alike.
    from vaisdc_mj.studies.runs.evaluate import evaluate

    kw = {"segments": 10, "time_limit": 2.0}
    runs = [
        evaluate(
            "soft_tool",
            "runout_force",
            "lqg-strain",
            episodes=3,
            task_kwargs=kw,
            design=identified,
            batch=b,
        )[0]
        for b in (True, False)
    ]
    a, b = (json.dumps(r["per_episode"], sort_keys=True) for r in runs)
    assert a == b and all(e["return"] > 0 for e in runs[0]["per_episode"])


def _gauges(m):
    # Each curvature station's gauge [a, b] (m) as the MJCF records it, None where absent.
    out = []
    for j in (1, 2, 3):
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, f"curvature_{j}_gauge")
        out.append(None if i < 0 else m.numeric(f"curvature_{j}_gauge").data.tolist())
    return out


@pytest.mark.parametrize(
    "kw, stations",
    [
        ({"segments": 10}, 3),
        ({"segments": 10, "base": "free"}, 3),
        ({"segments": 1}, 1),
        ({"segments": 2}, 2),
    ],
)
def test_curvature_stations_read_the_mean_curvature_over_their_gauges(kw, stations):
    # A hinge angle is its element's integrated curvature, so a station reads the sum of
    # its gauge's hinge angles over the gauge's length; the gauges tile the tool (less a
    # free base's pin, which does not bend). Physics unchanged: the tendons carry no force.
    from vaisdc_mj.sim.plants import plant_settings
    from vaisdc_mj.sim.plants.chain import curvature

    plant = MujocoPlant(plant_settings("mujoco", kw))
    m, d, lay = plant.model, plant.data, plant.layout
    gauges = _gauges(m)
    assert sum(g is not None for g in gauges) == stations
    spans = [g for g in gauges if g is not None]
    assert all(a < b for a, b in spans) and spans[-1][1] == pytest.approx(L)
    assert all(p[1] == pytest.approx(q[0]) for p, q in zip(spans[:-1], spans[1:], strict=False))
    free = kw.get("base") == "free"
    assert spans[0][0] == (pytest.approx(lay.lengths[0] / 2) if free else 0.0)
    q = np.random.default_rng(1).normal(0.0, 0.05, lay.segments)
    d.qpos[lay.hinge_q] = q
    mujoco.mj_forward(m, d)
    c = curvature(lay, d.sensordata)
    lengths = np.array([0.0 if g is None else g[1] - g[0] for g in gauges])
    assert np.isnan(c).sum() == 3 - stations
    assert np.nansum(c * lengths) == pytest.approx(q[1:].sum() if free else q.sum(), rel=1e-12)
    # The hinges' positions put each in the gauge that holds its element's midpoint.
    s = lay.hinge_positions
    assert all(
        a - 1e-12 <= s[i] <= b + 1e-12
        for i in range(1 if free else 0, lay.segments)
        for a, b in [next(g for g in spans if g[0] - 1e-12 <= s[i] <= g[1] + 1e-12)]
    )
    assert m.ntendon == stations and all(m.tendon_stiffness == 0) and all(m.tendon_damping == 0)


def test_the_identified_curvature_rows_are_the_beam_columns_shape(identified):
    # The beam-column of the base-moment test (axial f, lateral tip load P) bends with
    # kappa(s) = P sin(k (L - s)) / (EI k cos kL); with theta = delta / L, a gauge [a, b]
    # reads on average kappa / theta = k L (cos k(L - b) - cos k(L - a)) /
    # ((b - a)(sin kL - kL cos kL)) (3 (L - s) / L^2 at f -> 0). The identified rows,
    # fitted from dynamic bursts, must match it below the buckling load.
    gauges = _gauges(MujocoPlant(ChainSettings(segments=10)).model)
    for f in (0.5, 1.0, 2.0):
        k = math.sqrt(f / EI)
        for j, (a, b) in enumerate(gauges, start=1):
            beam = (
                k
                * L
                * (math.cos(k * (L - b)) - math.cos(k * (L - a)))
                / ((b - a) * (math.sin(k * L) - k * L * math.cos(k * L)))
            )
            row = identified.output_row(f"curvature-{j}", f)
            assert row[0] == row[2] == row[3] == 0.0
            assert row[1] == pytest.approx(beam, rel=0.02), (f, j)
    # The angle alone explains the base third to 3% of its holdout variation; towards
    # the tip, where the higher modes show, to 10% (measured 0.7-2.7% and 4.6-10%).
    # (No rate entry: a curvature is the shape itself.)
    res = [
        [fit["outputs"][f"curvature-{j}"]["holdout_normalised_residual"] for j in (1, 2, 3)]
        for fit in identified.meta["fit"]
    ]
    assert max(r[0] for r in res) < 0.05 and max(max(r) for r in res) < 0.15
    assert PaperDesignModel().output_row("curvature-1", 1.0) is None


def test_the_lqg_on_a_curvature_station_holds_the_chain_batched_as_one_at_a_time(identified):
    # The encoder and the three gratings (noise 0.01 1/m): the LQG holds the clamped
    # chain (with a rate entry in the stations' rows it ran away in seeds 0 and 4: the
    # stations' disagreement, the higher modes, was read as a rate); a batch's readings
    # equal one-at-a-time runs bit for bit; a plant without a station (N = 1 has the
    # middle one only) is a one-line refusal.
    from vaisdc_mj.sim.plants import plant_settings

    stations = ["curvature-1", "curvature-2", "curvature-3"]
    models = tuple((c, SensorModel(std=1e-2)) for c in stations)
    scs = [get_scenario("runout", seed=s) for s in (0, 4)]
    scs = [type(sc)(**{**sc.__dict__, "sensors": models}) for sc in scs]
    settings = ChainSettings(segments=10)
    opts = {"kalman": {"sensors": ["encoder", *stations]}}
    one = [
        simulate(MujocoPlant(settings), make_controller("lqg", identified, DT, opts), sc)
        for sc in scs
    ]
    assert all(t.completed and np.max(np.abs(t.z[-50:, 1])) < 0.05 for t in one)
    assert np.isfinite(one[0].readings[:, CHANNELS.index("curvature-3")]).all()
    batch = simulate_batch(
        settings, [make_controller("lqg", identified, DT, opts) for _ in scs], scs
    )
    for a, b in zip(one, batch, strict=True):
        assert a.z.tobytes() == b.z.tobytes() and a.readings.tobytes() == b.readings.tobytes()
    short = MujocoPlant(plant_settings("mujoco", {"segments": 1}))
    with pytest.raises(ConfigError, match="reads the curvature-1 sensor; this plant has none"):
        simulate(short, make_controller("lqg", identified, DT, opts), scs[0])


def test_a_full_linearisations_curvature_rows_are_its_stations_readings():
    # The rows the oracle's filter reads (`full_state_rows`) against the MJCF sensors at a
    # bent state: exact, the stations being linear in the hinge angles.
    from vaisdc_mj.sim.plants.chain import curvature
    from vaisdc_mj.studies.designing.linearize import full_state_rows, linearize_plant

    plant = MujocoPlant(ChainSettings(segments=4))
    lin = linearize_plant(plant, 1.0)
    rows = full_state_rows(lin, plant)
    assert {"curvature-1", "curvature-2", "curvature-3"} <= set(rows)
    m, d, lay = plant.model, plant.data, plant.layout
    d.qpos[lay.hinge_q] = [0.03, -0.02, 0.05, 0.01]
    d.qvel[lay.hinge_v] = [0.4, 0.1, -0.3, 0.2]
    mujoco.mj_forward(m, d)
    dx = plant.full_state() - lin.x0
    got = [rows[f"curvature-{j}"] @ dx for j in (1, 2, 3)]
    np.testing.assert_allclose(got, curvature(lay, d.sensordata), rtol=1e-12, atol=1e-15)


def test_a_channels_noise_does_not_depend_on_the_other_channels_models():
    # Each channel draws from its own stream: giving the curvature stations noise leaves
    # the base moment's readings as they were (same seed).
    signals = np.tile(np.arange(len(CHANNELS), dtype=float), (30, 1))
    one = SensorBank({"base-moment": SensorModel(std=1e-3)}, dt=DT, seed=5)
    two = SensorBank(
        {"base-moment": SensorModel(std=1e-3), "curvature-1": SensorModel(std=1e-2)}, dt=DT, seed=5
    )
    a = np.array([one.read(s)[0] for s in signals])
    b = np.array([two.read(s)[0] for s in signals])
    i, j = CHANNELS.index("base-moment"), CHANNELS.index("curvature-1")
    assert a[:, i].tobytes() == b[:, i].tobytes() and np.std(a[:, i] - i) > 5e-4
    assert np.all(a[:, j] == j) and np.std(b[:, j] - j) > 5e-3


@pytest.mark.parametrize("value, ok", [("0", True), ("2.5", False), ("10", False)])
def test_the_mjcf_can_drop_or_refuse_its_curvature_stations(tmp_path, value, ok):
    # curvature_stations = 0: no tendons, every station NaN (a plant that lacks them);
    # a count that is not an integer from 0 to 9 is a one-line error naming it.
    from vaisdc_mj.sim.plants.chain import curvature
    from vaisdc_mj.sim.plants.mujoco_model import model_dir

    (tmp_path / "scene.xml").write_text((model_dir() / "scene.xml").read_text())
    xml = (model_dir() / "soft_tool.xml").read_text()
    xml = xml.replace(
        'name="curvature_stations" data="3"', f'name="curvature_stations" data="{value}"'
    )
    (tmp_path / "soft_tool.xml").write_text(xml)
    settings = ChainSettings(segments=10, model_dir=str(tmp_path))
    if not ok:
        with pytest.raises(ConfigError, match=f"curvature_stations={float(value)!r}"):
            MujocoPlant(settings)
        return
    plant = MujocoPlant(settings)
    assert (
        plant.model.ntendon == 0 and np.isnan(curvature(plant.layout, plant.data.sensordata)).all()
    )


def test_a_delayed_sensor_passes_the_check_before_the_run(tmp_path, capsys):
    # The check before any write runs a short part of each controller's run: it must not
    # refuse a delay the run itself allows (a one-period check once did, for delay >= 2).
    from vaisdc_mj.cli import main

    def compare(delay: int, out: str) -> int:
        cfg = tmp_path / f"late{delay}.toml"
        cfg.write_text(
            f'[scenario]\npreset = "runout"\nduration = 0.2\n\n'
            f"[scenario.sensors.encoder]\ndelay = {delay}\n"
        )
        return main(["compare", "--config", str(cfg), "--controllers", "lqg", "--out", out])

    assert compare(3, str(tmp_path / "ok")) == 0
    assert compare(11, str(tmp_path / "late")) == 2  # past the run's 10 periods
    assert "delay=11; expected at most the run's 10 control periods" in capsys.readouterr().err
    assert not (tmp_path / "late").exists()


def test_a_tabulated_output_row_is_interpolated_once(identified):
    # The filter keeps the model's own nodes for a force-dependent row: its H(f), in numpy
    # and in the compiled steady step, is the model's row at f (before, the row was
    # tabulated again on the gain table's 64 nodes and interpolated a second time).
    rng = np.random.default_rng(5)
    forces = rng.uniform(identified.forces[0], identified.forces[-1], 25)
    for steady in (True, False):
        kf = KalmanFilter(
            identified, DT, KalmanSettings(sensors=("encoder", "base-moment"), steady=steady)
        )
        for f in forces:
            np.testing.assert_array_equal(
                kf.output_matrix(f)[1], identified.output_row("base-moment", f)
            )
    kf = KalmanFilter(identified, DT, KalmanSettings(sensors=("encoder", "base-moment")))
    assert kf.tables is not None  # (the compiled step on the model's tables)
    for f in forces[:5]:
        kf.reset(np.array([1e-3, 2e-3]), f)
        kf.z = rng.normal(0.0, 1e-2, 4)
        z0, y = kf.z.copy(), rng.normal(0.0, 1e-2, 2)
        kf.update(y, f, 0.3)
        A, B = identified.discrete(f, DT)
        prior = A @ z0 + B[:, 0] * 0.3
        np.testing.assert_allclose(
            kf.innovation, y - kf.output_matrix(f) @ prior, rtol=0, atol=1e-15
        )
