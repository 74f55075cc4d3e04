"""Design models of any order: ARX fits in their shift state, the order table, LQR on them."""

import json

import numpy as np
import pytest

from vaisdc_mj.controllers import make_controller
from vaisdc_mj.model.design import (
    HistoryDesignModel,
    PaperDesignModel,
    history_rate_map,
    history_states,
)
from vaisdc_mj.model.design_files import load_design_model, save_design_model
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.plants import make_plant
from vaisdc_mj.sim.scenarios import get_scenario
from vaisdc_mj.sim.simulation import simulate
from vaisdc_mj.studies.designing.identify import (
    IdentifySettings,
    check_order,
    fit_history,
    history_maps,
    identify_order,
    stabilisable,
)

DT = 0.02


def _bursts(A, B, n, steps, rng):
    # Bursts of a known discrete system with a random binary input, as identify runs them.
    out = []
    for _ in range(n):
        z = rng.normal(0.0, [1e-3, 1e-2, 1e-2, 1e-1])
        Z, U = [z], []
        for _ in range(steps):
            u = float(rng.choice((-0.3, 0.3)))
            z = A @ z + B[:, 0] * u
            Z.append(z)
            U.append(u)
        out.append((np.array(Z), np.array(U), None))
    return out


def test_an_arx_of_two_lags_is_exact_for_a_four_state_plant_seen_through_two_outputs():
    # A 4-state system whose outputs (x, theta) are observable in two steps has an exact
    # ARX form of two lags: the fit recovers it, and its shift-state realisation has the
    # plant's input-output map (impulse response) to rounding.
    A, B = PaperDesignModel().discrete(2.0, DT)
    coef = fit_history(_bursts(A, B, 20, 12, np.random.default_rng(0)), 2)
    Ah, Bh = history_maps(coef, 2)
    C = np.zeros((2, 4))
    C[0, 0] = C[1, 1] = 1.0
    Ch = history_rate_map(2, DT)[:2]
    true = [C @ np.linalg.matrix_power(A, k) @ B[:, 0] for k in range(30)]
    ours = [Ch @ np.linalg.matrix_power(Ah, k) @ Bh for k in range(30)]
    np.testing.assert_allclose(ours, true, rtol=0, atol=1e-9 * np.abs(true).max())
    # The eigenvalues of the plant are among the realisation's (the rest: the shift's).
    lam = np.linalg.eigvals(Ah)
    assert all(np.min(np.abs(lam - p)) < 1e-6 for p in np.linalg.eigvals(A))
    assert stabilisable(Ah, Bh)


def test_the_shift_state_steps_as_the_arx_recursion():
    rng = np.random.default_rng(1)
    for lags in (1, 3, 5):
        coef = rng.normal(0.0, 0.3, (3 * lags, 2))
        A, B = history_maps(coef, lags)
        ys = [rng.normal(size=2) for _ in range(lags)][::-1]  # y_{-lags+1} .. y_0
        us = [float(u) for u in rng.normal(size=lags + 20)]
        s = np.concatenate([*ys[::-1], np.array(us[: lags - 1][::-1])])
        y_hist, u_hist = list(ys), us[: lags - 1]
        for t in range(20):
            u = us[lags - 1 + t]
            reg = np.concatenate(
                [*(y_hist[-1 - i] for i in range(lags)), np.array([u, *u_hist[::-1][: lags - 1]])]
            )
            y_next = reg @ coef
            s = A @ s + B * u
            np.testing.assert_allclose(s[:2], y_next, rtol=1e-12, atol=1e-12)
            y_hist.append(y_next)
            u_hist.append(u)
        assert len(history_states(lags)) == 3 * lags - 1


def test_auto_keeps_the_structured_model_where_it_is_exact_and_lqr_designs_on_any_order(tmp_path):
    # On the paper plant the structured 4-state fit is exact: auto keeps 4. The ARX model
    # of two lags is exact too; LQR designed on it, building its state from the readings,
    # holds the paper plant as the 4-state LQR does.
    make = lambda: make_plant("paper")  # noqa: E731
    s = IdentifySettings(forces=(1.0, 2.0, 4.0))
    model, table = identify_order(make, "auto", s)
    assert table["chosen"] == 4 and model.n_states == 4
    # (the plant is nonlinear: both at about 1e-5, below the 1e-3 floor; one lag is not enough)
    assert table["worst"]["4"] < 1e-4 and table["worst"]["5"] < 1e-4 and table["worst"]["2"] > 0.01
    arx, one = identify_order(make, 5, s)
    assert isinstance(arx, HistoryDesignModel) and arx.lags == 2 and one["orders"] == [5]
    path = save_design_model(arx, tmp_path / "arx.json")
    back = load_design_model(path)
    assert isinstance(back, HistoryDesignModel) and back.lags == 2
    np.testing.assert_array_equal(back.Ad, arx.Ad)
    sc = get_scenario("linear")
    tr = simulate(make(), make_controller("lqr", back, DT), sc)
    ref = simulate(make(), make_controller("lqr", PaperDesignModel(), DT), sc)
    iae = [float(np.sum(np.abs(t.z[:-1, 1])) * DT) for t in (tr, ref)]
    assert tr.completed and np.max(np.abs(tr.z[-50:, 1])) < 0.01
    assert iae[0] == pytest.approx(iae[1], rel=0.25)
    for name in ("mpc", "lqg"):
        with pytest.raises(ConfigError, match="needs a 4-state design model"):
            make_controller(name, back, DT)


def test_an_order_the_tool_or_the_data_cannot_give_is_a_one_line_error(tmp_path, capsys):
    from vaisdc_mj.cli import main

    s = IdentifySettings()
    for bad in ("0", "3", "18", "x", "-5", "4.0"):
        with pytest.raises(ConfigError, match="expected auto or one of"):
            check_order(bad, s)
    with pytest.raises(ConfigError, match="needs more data"):
        check_order(17, IdentifySettings(burst_steps=5))
    out = tmp_path / "o"
    for args, word in [
        (["identify", "--plant", "paper", "--order", "3", "--out", str(out)], "--order '3'"),
        (
            ["gap", "--scenario", "linear", "--segments", "2", "--order", "5", "--out", str(out)],
            "add --close",
        ),
        (
            [
                "gap",
                "--scenario",
                "linear",
                "--segments",
                "2",
                "--close",
                "--order",
                "5",
                "--controllers",
                "lqr,mpc",
                "--out",
                str(out),
            ],
            "drop mpc",
        ),
    ]:
        assert main(args) == 2
        err = capsys.readouterr().err
        assert word in err and len(err.strip().splitlines()) == 1 and not out.exists()
    # A fixed order writes its row of the table beside the model.
    assert (
        main(["identify", "--plant", "paper", "--order", "8", "--forces", "1,3", "--out", str(out)])
        == 0
    )
    table = json.loads((out / "order.json").read_text())
    assert table["orders"] == [8] and table["chosen"] == 8
    assert load_design_model(out / "design_model.json").n_states == 8
