"""Evaluation statistics against computations done another way, and the CLI at scale."""

import json

import numpy as np
import pytest
from scipy import stats as sps

from vaisdc_mj.cli import main
from vaisdc_mj.sim.stats import iqm, performance_profile, probability_of_improvement, summary


def test_iqm_is_the_mean_of_the_middle_half():
    x = np.random.default_rng(0).normal(size=400)
    s = np.sort(x)
    assert iqm(x) == pytest.approx(s[100:300].mean(), rel=1e-12)


def test_probability_of_improvement_is_mann_whitney():
    rng = np.random.default_rng(1)
    x, y = rng.normal(1.0, 1.0, 60), rng.normal(0.0, 1.0, 80)
    u = sps.mannwhitneyu(x, y).statistic
    poi = probability_of_improvement(x, y, seed=3)
    assert poi["value"] == pytest.approx(u / (60 * 80))
    lo, hi = poi["ci95"]
    assert lo < poi["value"] < hi and 0.5 < lo  # clearly better, and the interval says so
    assert probability_of_improvement(x, y, seed=3) == poi  # seeded


def test_bootstrap_intervals_cover_the_true_mean_at_about_95_percent():
    rng = np.random.default_rng(2)
    hits = 0
    for k in range(200):
        s = summary(rng.normal(5.0, 2.0, 50), seed=k)
        hits += s["mean_ci95"][0] <= 5.0 <= s["mean_ci95"][1]
    assert 0.88 <= hits / 200 <= 0.99


def test_performance_profile():
    prof = performance_profile({"a": [1, 2, 3, 4]}, np.array([0.0, 2.5, 4.0]))
    assert prof == {"a": [1.0, 0.5, 0.0]}


def test_evaluate_several_controllers_on_the_same_episodes(tmp_path):
    out = tmp_path / "ev"
    args = [
        "evaluate",
        "--task",
        "soft_tool/runout_force",
        "--controllers",
        "lqr,random",
        "--episodes",
        "6",
        "--seed",
        "2",
        "--time-limit",
        "1.0",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    res = json.loads((out / "evaluation.json").read_text())
    lqr, rnd = res["controllers"]["lqr"], res["controllers"]["random"]
    assert lqr["return"]["n"] == rnd["return"]["n"] == 6
    poi = res["probability_of_improvement"]
    assert poi["lqr > random"]["value"] == pytest.approx(1.0 - poi["random > lqr"]["value"])
    assert poi["lqr > random"]["value"] > 0.9
    assert (out / "performance_profile.png").is_file()


def test_evaluate_needs_exactly_one_of_controller_and_controllers(capsys, tmp_path):
    assert main(["evaluate", "--task", "soft_tool/runout_force", "--out", str(tmp_path)]) == 2
    assert (
        main(
            [
                "evaluate",
                "--task",
                "soft_tool/runout_force",
                "--controllers",
                "lqr,lqr",
                "--out",
                str(tmp_path),
            ]
        )
        == 2
    )


def test_evaluation_does_not_depend_on_how_the_episodes_are_split():
    from vaisdc_mj.studies.runs.evaluate import evaluate

    kw = {"time_limit": 0.6}
    serial, _ = evaluate("soft_tool", "impulse_force", "lqr", episodes=5, seed=4, task_kwargs=kw)
    pooled, _ = evaluate(
        "soft_tool", "impulse_force", "lqr", episodes=5, seed=4, task_kwargs=kw, workers=2
    )
    assert json.dumps(serial, sort_keys=True) == json.dumps(pooled, sort_keys=True)
    other, _ = evaluate("soft_tool", "impulse_force", "lqr", episodes=5, seed=5, task_kwargs=kw)
    assert other["per_episode"] != serial["per_episode"]
