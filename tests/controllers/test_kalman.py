"""The Kalman filter against an independent filter, the DARE, and what sensors can see."""

import numpy as np
import pytest
import scipy.linalg

from vaisdc_mj.controllers import make_controller
from vaisdc_mj.controllers.kalman import KalmanFilter, KalmanSettings
from vaisdc_mj.model.design import PaperDesignModel
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.plants import make_plant
from vaisdc_mj.sim.scenarios import get_scenario
from vaisdc_mj.sim.simulation import simulate

DT = 0.02


def _textbook(A, B, H, Q, R, z0, P0, ys, us):
    # The predict-correct recursion written out, as a textbook states it.
    z, P, out, gains = z0.copy(), P0.copy(), [], []
    for y, u in zip(ys, us, strict=True):
        zp = A @ z + B[:, 0] * u
        Pp = A @ P @ A.T + Q
        K = Pp @ H.T @ np.linalg.inv(H @ Pp @ H.T + R)
        z = zp + K @ (y - H @ zp)
        P = (np.eye(len(z)) - K @ H) @ Pp
        out.append(z)
        gains.append(K)
    return np.array(out), gains


@pytest.mark.parametrize(
    "sensors, std", [(("encoder", "chord"), (1e-4, 2e-3)), (("encoder",), (1e-4,))]
)
def test_the_filter_equals_a_textbook_filter_and_converges_to_the_dare_gain(sensors, std):
    model, f = PaperDesignModel(), 2.5
    s = KalmanSettings(sensors=sensors, measurement_std=std, steady=False)
    kf = KalmanFilter(model, DT, s)
    H, Q, R = s.matrices()
    A, B = model.discrete(f, DT)
    rng = np.random.default_rng(0)
    n = 600
    ys = rng.normal(0.0, 1.0, (n, len(sensors))) * np.asarray(std) + rng.normal(0, 0.01, (n, 1))
    us = rng.uniform(-1.0, 1.0, n)
    z0 = kf.reset(ys[0], f)
    P0 = kf.P.copy()
    ours = np.array([kf.update(y, f, u) for y, u in zip(ys[1:], us[:-1], strict=True)])
    ref, gains = _textbook(A, B, H, Q, R, z0, P0, ys[1:], us[:-1])
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9 * np.abs(ref).max())
    # The time-varying gain converges to the steady-state gain of the dual DARE.
    P = scipy.linalg.solve_discrete_are(A.T, H.T, Q, R)
    L = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    np.testing.assert_allclose(gains[-1], L, rtol=0, atol=1e-9 * np.abs(L).max())
    steady = KalmanFilter(model, DT, KalmanSettings(sensors=sensors, measurement_std=std))
    np.testing.assert_allclose(
        steady.gain(steady.forces[10]), _dare_gain(model, steady.forces[10], H, Q, R), rtol=1e-12
    )


def _dare_gain(model, f, H, Q, R):
    A, _ = model.discrete(f, DT)
    P = scipy.linalg.solve_discrete_are(A.T, H.T, Q, R)
    return P @ H.T @ np.linalg.inv(H @ P @ H.T + R)


def test_a_sensor_set_that_cannot_see_the_state_is_a_one_line_error():
    # The chord alone never sees the base position: x enters nothing the chord obeys.
    with pytest.raises(ConfigError, match=r"unobservable at f = .* \(mostly x\) is never seen"):
        KalmanFilter(
            PaperDesignModel(), DT, KalmanSettings(sensors=("chord",), measurement_std=(1e-3,))
        )
    for bad, word in [
        ({"sensors": ("encoder", "encoder")}, "distinct"),
        ({"sensors": ("gyro",)}, "gyro"),
        ({"measurement_std": (1e-4,)}, "one per sensor"),
        ({"process_std": (1e-5, -1.0, 0.0, 0.0)}, "process_std holds -1.0"),
    ]:
        with pytest.raises(ConfigError, match=word):
            KalmanSettings(**bad)


@pytest.mark.parametrize("name, plain", [("lqg", "lqr"), ("mpc-kf", "mpc")])
def test_output_feedback_on_noisy_sensors_tracks_the_true_state_and_stabilises(name, plain):
    plant = make_plant("paper")
    sc = get_scenario("runout")
    noisy = type(sc)(**{**sc.__dict__, "sensor_noise": (1e-4, 2e-3, 0.0, 0.0), "seed": 3})
    c = make_controller(name, plant.design_model, DT)
    ests = []

    def on_step(step):
        ests.append(c.estimate.copy())  # the estimate of z at the step's sample

    tr = simulate(plant, c, noisy, on_step=on_step)
    assert tr.completed and np.max(np.abs(tr.z[-50:, 1])) < 0.01
    err = np.array(ests)[50:] - tr.z[50 : len(ests)]  # (after the first second)
    # Filtered, theta is known better than the chord sensor reads it (std 2e-3 rad;
    # measured 1.13e-3), and x better than the encoder (1e-4 m; measured 5.9e-5).
    assert np.sqrt(np.mean(err[:, 1] ** 2)) < 0.75 * 2e-3
    assert np.sqrt(np.mean(err[:, 0] ** 2)) < 0.75 * 1e-4
    lqr = simulate(plant, make_controller(plain, plant.design_model, DT), noisy)
    # Through the filter the input is quieter than the LQR's on the raw noisy state.
    assert np.sum(np.abs(np.diff(tr.u))) < np.sum(np.abs(np.diff(lqr.u)))


def test_innovation_statistics_hold_on_data_the_filter_models_exactly():
    # Data from the design model itself with exactly the filter's noise: the NIS mean and
    # the innovations' lag-1 autocorrelation must fall in their 95% bands; with the
    # measurement noise understated 3x the NIS mean must fall far above its band.
    model, f = PaperDesignModel(), 2.0
    A, B = model.discrete(f, DT)
    s = KalmanSettings()
    H, Q, R = s.matrices()
    rng = np.random.default_rng(7)
    n = 3000
    K_stab = np.array([-11.5, -283.0, -40.0, -44.5])  # (a stabilising gain keeps x bounded)
    x, ys, us = np.zeros(4), [], []
    for _ in range(n):
        ys.append(H @ x + rng.multivariate_normal(np.zeros(2), R))
        us.append(float(-K_stab @ x + rng.uniform(-0.05, 0.05)))
        x = A @ x + B[:, 0] * us[-1] + rng.multivariate_normal(np.zeros(4), Q)

    def run(settings):
        kf = KalmanFilter(model, DT, settings)
        kf.reset(ys[0], f)
        for k in range(1, n):
            kf.update(ys[k], f, us[k - 1])
        return kf.innovation_statistics()

    st = run(s)
    lo, hi = st["nis_mean_band95"]
    assert st["samples"] == n - 1 and lo <= st["nis_mean"] <= hi
    assert all(abs(v) <= st["whiteness_band95"] for v in st["lag1_autocorrelation"])
    wrong = run(KalmanSettings(measurement_std=tuple(v / 3 for v in s.measurement_std)))
    assert wrong["nis_mean"] > 2 * wrong["nis_mean_band95"][1]


def test_the_time_varying_filters_nis_uses_its_own_innovation_covariance():
    # In time-varying mode the NIS divides by the S_k the filter corrected with, not the
    # steady table's S(f): checked against a textbook filter from the same start (before,
    # the steady S made the NIS of the first updates, whose P is still large, far too big).
    model, f = PaperDesignModel(), 2.0
    A, B = model.discrete(f, DT)
    rng = np.random.default_rng(3)
    kf = KalmanFilter(model, DT, KalmanSettings(steady=False))
    H, Q, R = kf.output_matrix(f), kf.Qn, kf.Rn
    x, ys, us = np.array([0.0, 0.05, 0.0, 0.0]), [], []
    K_stab = np.array([-11.5, -283.0, -40.0, -44.5])
    for _ in range(400):
        ys.append(H @ x + rng.multivariate_normal(np.zeros(2), R))
        us.append(float(-K_stab @ x))
        x = A @ x + B[:, 0] * us[-1] + rng.multivariate_normal(np.zeros(4), Q)
    z = kf.reset(ys[0], f)
    P = kf.P.copy()
    nis = []
    for k in range(1, len(ys)):
        kf.update(ys[k], f, us[k - 1])
        Pp = A @ P @ A.T + Q
        S = H @ Pp @ H.T + R
        prior = A @ z + B[:, 0] * us[k - 1]
        nu = ys[k] - H @ prior
        L = Pp @ H.T @ np.linalg.inv(S)
        z = prior + L @ nu
        P = (np.eye(4) - L @ H) @ Pp @ (np.eye(4) - L @ H).T + L @ R @ L.T
        nis.append(float(nu @ np.linalg.solve(S, nu)))
    st = kf.innovation_statistics()
    assert st["nis_mean"] == pytest.approx(np.mean(nis), rel=1e-9)
    lo, hi = st["nis_mean_band95"]
    assert lo <= st["nis_mean"] <= hi


def test_compare_sensors_sets_what_the_estimating_controllers_read(tmp_path, capsys):
    import json

    from vaisdc_mj.cli import main

    bad = tmp_path / "bad"
    assert (
        main(["compare", "--controllers", "lqr,lqg", "--sensors", "chord", "--out", str(bad)]) == 2
    )
    assert "unobservable" in capsys.readouterr().err and not bad.exists()
    assert main(["compare", "--controllers", "lqr", "--sensors", "encoder", "--out", str(bad)]) == 2
    out = tmp_path / "ok"
    args = [
        "compare",
        "--scenario",
        "runout",
        "--controllers",
        "lqr,lqg,mpc-kf",
        "--sensors",
        "encoder",
        "--no-figures",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    m = json.loads((out / "metrics.json").read_text())["controllers"]
    assert m["lqg"]["estimation"]["sensors"] == ["encoder"] == m["mpc-kf"]["estimation"]["sensors"]
    assert "estimation" not in m["lqr"] and m["lqg"]["stable"]


def test_the_sensing_study_tables_the_estimation_gap_and_selects_sensors(tmp_path, capsys):
    import json

    from vaisdc_mj.cli import main

    assert main(["sensing", "--segments", "2", "--seeds", "1", "--out", str(tmp_path / "b")]) == 2
    assert "--seeds" in capsys.readouterr().err and not (tmp_path / "b").exists()
    out = tmp_path / "s"
    args = [
        "sensing",
        "--segments",
        "2",
        "--base",
        "free",
        "--scenario",
        "linear",
        "--seeds",
        "2",
        "--workers",
        "1",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    rec = json.loads((out / "sensing.json").read_text())
    rows = {r["sensing"]: r for r in rec["rows"]}
    assert set(rows) == {"full state", "encoder", "encoder, chord"}
    assert rows["full state"]["unstable"] == 0 and rows["encoder, chord"]["over_full_state"] < 1.5
    # J beside the IAE: each run's own cost, summarised as the IAE is.
    assert all(len(r["cost_per_seed"]) == 2 and r["cost"]["iqm"] > 0 for r in rec["rows"])
    assert "| J IQM [95% CI] |" in (out / "sensing.md").read_text()
    # The filter's consistency per sensor set, pooled over the seeds' samples.
    from scipy.stats import chi2

    c = rows["encoder, chord"]["consistency"]
    assert c["runs"] == 2 and c["nis_expected"] == 2 and c["samples"] > 100
    N = c["samples"]
    assert c["nis_mean_band95"] == pytest.approx(
        [chi2.ppf(0.025, 2 * N) / N, chi2.ppf(0.975, 2 * N) / N]
    )
    lo, hi = c["nis_mean_band95"]
    inside = (
        lo <= c["nis_mean"] <= hi
        and max(map(abs, c["lag1_autocorrelation"])) <= (c["whiteness_band95"])
    )
    assert c["in_band"] == inside and (c["by"] == "") == inside
    assert "filter consistent |" in (out / "sensing.md").read_text()
    assert rows["full state"].get("consistency") is None
    sel = rec["smallest_enough"]["paper-designed"]
    assert sel["full_state_unstable"] == 0 and sel["sensors"] in ("encoder", "encoder, chord", None)


@pytest.mark.parametrize("name, plain", [("lqg", "lqr"), ("mpc-kf", "mpc")])
def test_the_estimating_controller_is_its_inner_controller_on_the_estimate(name, plain):
    # Estimated hands its checked estimate straight to the inner law (`act`, no second
    # check): each input equals the plain controller's on an observation of that estimate,
    # bit for bit; a non-finite reading or force still ends the episode.
    from vaisdc_mj.controllers.base import Observation
    from vaisdc_mj.model.errors import NumericalError

    plant = make_plant("paper")
    sc = get_scenario("runout")
    noisy = type(sc)(**{**sc.__dict__, "sensor_noise": (1e-4, 2e-3, 0.0, 0.0), "seed": 3})
    rec = simulate(plant, make_controller(plain, plant.design_model, DT), noisy)
    c = make_controller(name, plant.design_model, DT)
    twin = make_controller(plain, plant.design_model, DT)
    for k in range(rec.n_steps):
        u, _ = c(Observation(t=float(rec.t[k]), z=rec.z[k], f_measured=float(rec.f[k])))
        v, _ = twin(Observation(t=float(rec.t[k]), z=c.estimate, f_measured=float(rec.f[k])))
        assert u == v, k
    nan_chord = np.array([0.0, np.nan, 0.0, 0.0, 0.0, 0.0, 0.0])  # (the channels' order)
    for y, f in ((nan_chord, 2.0), (None, float("nan"))):
        c.reset()
        c(Observation(t=0.0, z=np.zeros(4), f_measured=2.0))
        with pytest.raises(NumericalError, match="not finite"):
            c(Observation(t=0.02, z=np.zeros(4), f_measured=f, y=y))


def test_the_steady_filters_nis_uses_the_innovation_covariance_its_gains_imply():
    # Monte Carlo of the steady filter itself: the truth starts as reset's covariance says
    # (its unmeasured rates of variance 1), process and measurement noise are the filter's.
    # The spread of the innovations at each update is the implied S_k (2000 runs: within
    # 12% where the sampling error is about 3%), which at the first updates is far from
    # the steady table's S; the NIS against it has mean 2 over every run.
    model, f, runs, steps = PaperDesignModel(), 2.0, 2000, 12
    A, B = model.discrete(f, DT)
    kf = KalmanFilter(model, DT, KalmanSettings())
    H, Q, R = kf.output_matrix(f), kf.Qn, kf.Rn
    rng = np.random.default_rng(11)
    inn = np.empty((runs, steps, 2))
    implied = None
    for r in range(runs):
        x = np.array([0.0, 0.0, *rng.normal(0.0, 1.0, 2)])
        kf.reset(H @ x + rng.multivariate_normal(np.zeros(2), R), f)
        for k in range(steps):
            x = A @ x + rng.multivariate_normal(np.zeros(4), Q)  # (u = 0)
            kf.update(H @ x + rng.multivariate_normal(np.zeros(2), R), f, 0.0)
            inn[r, k] = kf.innovation
        if implied is None:
            implied = kf.implied_innovation_cov()
            st = kf.innovation_statistics()
            assert st["nis_reference"].startswith("the S_k its steady gains imply")
    spread = np.einsum("rki,rkj->kij", inn, inn) / runs
    for k in (0, 3, 11):
        np.testing.assert_allclose(np.diag(spread[k]), np.diag(implied[k]), rtol=0.12)
    from vaisdc_mj.model.design import interpolate_tables

    table = interpolate_tables(kf.forces, np.array([f]), kf.innovation_cov)[0][0]
    assert np.diag(implied[0])[1] > 10 * np.diag(table)[1]
    nis = np.einsum("rki,kij,rkj->rk", inn, np.linalg.inv(implied), inn)
    assert nis.mean() == pytest.approx(2.0, rel=0.05)


def test_the_pooled_consistency_says_by_how_much_a_filter_is_out_of_band():
    from vaisdc_mj.studies.analyses.sensing import consistency

    def run(nis, lag, stable=True):
        st = {
            "samples": 400,
            "nis_mean": nis,
            "nis_expected": 2,
            "sensors": ["encoder", "chord"],
            "lag1_autocorrelation": lag,
        }
        plant = {"stable": stable, "estimation": {"innovation": st}}
        return {"status": "done", "metrics": {"plant": plant}}

    ok = consistency([run(2.01, [0.01, -0.02]), run(1.99, [-0.01, 0.0])])
    assert ok["in_band"] and ok["samples"] == 800 and ok["nis_mean"] == pytest.approx(2.0)
    bad = consistency([run(3.0, [0.01, -0.3]), run(3.2, [0.0, -0.2])])
    hi = bad["nis_mean_band95"][1]
    assert not bad["in_band"] and f"NIS {3.1 / hi - 1:.1%} above the band" in bad["by"]
    # A run that diverged is counted in the table, not pooled.
    assert consistency([run(2.0, [0.0, 0.0]), run(1e6, [0.9, 0.9], stable=False)])["in_band"]
    low = consistency([run(0.1, [0.0, 0.0])])
    assert f"NIS {0.1 / low['nis_mean_band95'][0]:.3g}x the band's bottom" == low["by"]
    assert "lag-1 -0.250 on chord" in bad["by"]
    assert consistency([{"status": "failed", "metrics": None}]) is None


def test_the_sensing_study_identifies_each_sets_noise_and_runs_filters_with_it(tmp_path):
    import json

    from vaisdc_mj.cli import main
    from vaisdc_mj.model.design import TabulatedDesignModel
    from vaisdc_mj.model.design_files import load_design_model, save_design_model
    from vaisdc_mj.studies.runs.sweep import read_results

    forces = np.array([0.5, 1.0, 2.0, 4.0, 8.0])
    Ad, Bd = PaperDesignModel().discrete_batch(forces, DT)
    model = save_design_model(
        TabulatedDesignModel(forces, Ad, Bd, DT, "identified"), tmp_path / "dm.json"
    )
    out = tmp_path / "s"
    args = [
        "sensing",
        "--segments",
        "2",
        "--base",
        "free",
        "--scenario",
        "linear",
        "--seeds",
        "2",
        "--duration",
        "3",
        "--design-model",
        str(model),
        "--noise",
        "assumed,identified",
        "--workers",
        "1",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    rec = json.loads((out / "sensing.json").read_text())
    fits = rec["identified_noise"]["redesigned"]
    assert [f["sensors"] for f in fits] == [["encoder"], ["encoder", "chord"]]
    stored = load_design_model(out / "redesigned-noise.json").meta["noise"]
    assert stored["seed"] == 1000 and set(stored["sets"]) == {"encoder", "encoder,chord"}
    for f in fits:  # (the likelihood at the fit is no worse than at the assumed noise)
        assert f["nll"] <= f["nll_assumed"] and f["q"] > 0 and f["r"] > 0
    rows = [(r["design"], r["sensing"], r["noise"]) for r in rec["rows"]]
    assert ("redesigned", "encoder, chord", "identified") in rows
    assert ("redesigned", "encoder, chord", "assumed") in rows
    # The identified rows ran filters that asked for the model's fit.
    ran = [
        r["config"]
        for r in read_results(out / "sensing.sqlite")
        if r["config"].get("controllers", {}).get("lqg", {}).get("kalman", {}).get("noise")
    ]
    assert len(ran) == 2 * 2 and all(
        c["design"]["file"].endswith("redesigned-noise.json") for c in ran
    )
