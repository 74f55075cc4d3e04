"""VAE-MPC: dataset, training, checkpoints, the controller in its three modes.

Tests train on a small dataset for a few epochs; the full training is the CLI's
and the benchmark's job.
"""

import dataclasses

import numpy as np
import pytest

from vaisdc_mj.controllers import make_controller
from vaisdc_mj.controllers.base import Observation
from vaisdc_mj.model.design import PaperDesignModel
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.metrics import compute_metrics
from vaisdc_mj.sim.plants import PaperPlant
from vaisdc_mj.sim.scenarios import get_scenario
from vaisdc_mj.sim.simulation import simulate
from vaisdc_mj.studies.vae.dataset import DatasetConfig, load_dataset, make_dataset
from vaisdc_mj.studies.vae.model import (
    NumpyDecoder,
    VAEConfig,
    load_checkpoint,
    save_checkpoint,
    train_vae,
)

EPOCHS = 8


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    folder = tmp_path_factory.mktemp("vae")
    path = make_dataset(DatasetConfig(episodes=10, duration=1.5, seed=3), folder)
    data = load_dataset(path)
    ckpt = train_vae(data, VAEConfig(epochs=EPOCHS, seed=1))
    ck_path = save_checkpoint(ckpt, folder / "vae.ckpt")
    return folder, data, ckpt, ck_path


def test_dataset_split_by_episode_and_hashed(small, tmp_path):
    folder, data, _, _ = small
    assert data.condition.shape[1] == 6 and data.sequence.shape[1] == 10
    val = data.is_val
    assert 0 < val.sum() < len(val)
    assert not set(data.episode[val]) & set(data.episode[~val])
    # The generating controller's settings travel with the data (a cache compares them).
    assert data.config["controller_settings"]["formulation"] == "condensed"
    # The default (condensed) QP's primal is the input sequence, its dual the bounds' duals.
    assert data.primal.shape[1] == 10 and data.dual.shape[1] == 10
    np.testing.assert_allclose(np.clip(data.primal, -10, 10), data.sequence, atol=1e-9)
    # A modified file is refused.
    import numpy as _np

    with _np.load(folder / "dataset.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["sequence"] = arrays["sequence"] + 1e-3
    _np.savez(tmp_path / "dataset.npz", **arrays)
    with pytest.raises(ConfigError, match="content hash"):
        load_dataset(tmp_path / "dataset.npz")


def test_training_lowers_validation_loss_and_is_deterministic(small):
    _, data, ckpt, _ = small
    h = ckpt["history"]
    assert h["val"][-1] < 0.5 * h["val"][0]
    again = train_vae(data, VAEConfig(epochs=EPOCHS, seed=1))
    for k, v in ckpt["state_dict"].items():
        assert np.array_equal(v.numpy(), again["state_dict"][k].numpy())
    other = train_vae(data, VAEConfig(epochs=2, seed=2))
    assert not np.array_equal(
        other["state_dict"]["dec.4.bias"].numpy(), ckpt["state_dict"]["dec.4.bias"].numpy()
    )


def test_checkpoint_round_trip_and_refusals(small, tmp_path):
    import torch

    _, data, ckpt, path = small
    loaded = load_checkpoint(path, dataset_hash=data.content_hash)
    assert loaded["dataset_hash"] == data.content_hash and loaded["config"]["latent"] == 2
    assert set(loaded["versions"]) >= {"torch", "numpy", "vaisdc_mj"}
    dec = NumpyDecoder(loaded)
    c = data.condition[:3]
    norm = loaded["norm"]
    with torch.no_grad():
        ref = loaded["model"].decode_mean(
            torch.tensor((c - norm["c_mean"]) / norm["c_std"], dtype=torch.float32)
        )
    ref = ref.numpy() * norm["u_std"] + norm["u_mean"]
    np.testing.assert_allclose(dec.batch(c), ref, atol=1e-4)
    np.testing.assert_allclose(dec(c[0]), ref[0], atol=1e-4)

    with pytest.raises(ConfigError, match="trained on dataset"):
        load_checkpoint(path, dataset_hash="0" * 64)
    raw = bytearray(path.read_bytes())
    raw[100] ^= 0xFF
    (tmp_path / "bad.ckpt").write_bytes(bytes(raw))
    with pytest.raises(ConfigError, match="corrupted"):
        load_checkpoint(tmp_path / "bad.ckpt")
    wrong = dict(ckpt, state_dict={**ckpt["state_dict"], "dec.4.bias": torch.zeros(7)})
    save_checkpoint(wrong, tmp_path / "shape.ckpt")
    with pytest.raises(ConfigError, match="does not fit"):
        load_checkpoint(tmp_path / "shape.ckpt")
    save_checkpoint(dict(ckpt, config={**ckpt["config"], "latent": 0}), tmp_path / "cfg.ckpt")
    with pytest.raises(ConfigError, match="bad config"):
        load_checkpoint(tmp_path / "cfg.ckpt")
    with pytest.raises(ConfigError, match="does not exist"):
        load_checkpoint(tmp_path / "none.ckpt")


@pytest.mark.parametrize("mode", ["vae-mpc", "vae-mpc-prior", "vae-mpc-amortized"])
def test_inputs_stay_within_bounds_in_every_mode(small, mode):
    _, _, _, path = small
    p = PaperPlant().params
    rng = np.random.default_rng(0)
    ctrl = make_controller(mode, PaperDesignModel(p), 0.02, {"checkpoint": str(path)})
    for _ in range(3):
        sc = dataclasses.replace(
            get_scenario("runout", seed=int(rng.integers(100))),
            initial_state=(0.0, float(rng.uniform(-0.4, 0.4)), 0.0, 0.0),
            duration=3.0,
        )
        tr = simulate(PaperPlant(p), ctrl, sc)
        assert np.max(np.abs(tr.u)) <= 10.0


def test_warm_reaches_the_mpc_input(small):
    _, _, _, path = small
    p = PaperPlant().params
    tight = {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 200000}
    vae = make_controller("vae-mpc", PaperDesignModel(p), 0.02, {"checkpoint": str(path), **tight})
    mpc = make_controller("mpc", PaperDesignModel(p), 0.02, {**tight, "polishing": True})
    for z in (np.array([0.0, 0.1, 0.0, 0.0]), np.array([0.02, -0.05, 0.1, 0.3])):
        vae.reset()
        mpc.reset()
        a, _ = vae(Observation(0.0, z, 2.0))
        b, _ = mpc(Observation(0.0, z, 2.0))
        assert a == pytest.approx(b, abs=1e-5)


@pytest.mark.parametrize("scenario", ["linear", "runout"])
@pytest.mark.parametrize("mode", ["vae-mpc", "vae-mpc-prior"])
def test_warm_and_prior_stabilise_the_paper_scenarios(small, scenario, mode):
    _, _, _, path = small
    p = PaperPlant().params
    tr = simulate(
        PaperPlant(p),
        make_controller(mode, PaperDesignModel(p), 0.02, {"checkpoint": str(path)}),
        get_scenario(scenario),
    )
    m = compute_metrics(tr)
    assert m["stable"] and m["settling_time"] is not None and m["settling_time"] < 3.0


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="train one with"):
        make_controller(
            "vae-mpc", PaperPlant().design_model, 0.02, {"checkpoint": str(tmp_path / "x.ckpt")}
        )


def test_cli_make_dataset_train_and_claims(tmp_path, capsys):
    from vaisdc_mj.cli import main

    assert (
        main(["make-dataset", "--out", str(tmp_path / "d"), "--episodes", "4", "--duration", "1.0"])
        == 0
    )
    assert (
        main(
            [
                "train-vae",
                "--data",
                str(tmp_path / "d"),
                "--out",
                str(tmp_path / "v.ckpt"),
                "--epochs",
                "3",
            ]
        )
        == 0
    )
    assert (tmp_path / "v.loss.png").stat().st_size > 1000
    assert "epoch 3/3" in capsys.readouterr().err
    assert (
        main(["train-vae", "--data", str(tmp_path / "nothing"), "--out", str(tmp_path / "w.ckpt")])
        == 2
    )
    assert "does not exist" in capsys.readouterr().err


@pytest.mark.parametrize("mode", ["vae-mpc", "vae-mpc-prior", "vae-mpc-amortized"])
def test_nan_state_is_detected(small, mode):
    from vaisdc_mj.model.errors import NumericalError

    ctrl = make_controller(mode, PaperPlant().design_model, 0.02, {"checkpoint": str(small[3])})
    with pytest.raises(NumericalError, match="not finite"):
        ctrl(Observation(0.0, np.array([0.0, float("nan"), 0.0, 0.0]), 2.0))


def test_early_stopping_keeps_the_best_epoch(small):
    import torch

    _, data, _, _ = small
    # A learning rate this large overshoots: the validation loss stops improving early.
    ck = train_vae(data, VAEConfig(epochs=60, seed=1, lr=0.05, batch=16, patience=3))
    val = ck["history"]["val"]
    best = ck["history"]["best_epoch"]
    assert len(val) < 60 and len(val) - best == 3  # stopped 3 epochs after its best
    assert val[best - 1] == min(val)
    # The weights kept are the best epoch's: their validation loss is that epoch's.
    again = train_vae(data, VAEConfig(epochs=best, seed=1, lr=0.05, batch=16))
    for k, v in again["state_dict"].items():
        assert torch.equal(v, ck["state_dict"][k]), k
    with pytest.raises(ConfigError, match="patience"):
        VAEConfig(patience=0)


@pytest.mark.parametrize(
    ("label", "ov"),
    [
        ("mpc", {"solver": "daqp", "warm_start": "shifted", "check_termination": 1}),
        ("mpc", {"solver": "osqp", "warm_start": "shifted", "check_termination": 1}),
        ("vae-mpc", {"solver": "daqp", "check_termination": 1}),
    ],
)
def test_the_timing_replay_follows_the_run(small, label, ov):
    # The computation verdict's timing rounds call a fresh controller on its run's own
    # observations: the same commands, call by call, so the same work is timed.
    from vaisdc_mj.sim.plants import make_plant
    from vaisdc_mj.studies.runs.experiment import CompareConfig, run_compare
    from vaisdc_mj.studies.vae.evaluation import replay

    if label == "vae-mpc":
        ov = {**ov, "checkpoint": str(small[3])}
    sc = dataclasses.replace(get_scenario("runout"), duration=2.0)
    cfg = CompareConfig(
        scenario=sc, controllers=(label,), overrides=((label, tuple(sorted(ov.items()))),)
    )
    _, trajs = run_compare(cfg, None, figures=False)
    tr = trajs[label]
    times, commands = replay(cfg, make_plant("paper", cfg.plant_settings), tr)
    np.testing.assert_array_equal(commands, tr.u_command)
    assert len(times) == len(tr.u_command) and np.all(times > 0)


def _timed(rounds_variant, rounds_shifted):
    base = {
        "energy": 1.0,
        "iae": 1.0,
        "iterations_mean": 1.0,
        "stable": True,
        "step_time_median_us": 50.0,
    }
    shifted = {**base, "step_time_rounds_us": rounds_shifted}
    return {
        "linear": {
            "mpc daqp (cold)": base,
            "mpc daqp (shifted plan)": shifted,
            "vae-mpc daqp warm": {**base, "step_time_rounds_us": rounds_variant},
        }
    }


def test_the_computation_verdict_needs_every_timing_round():
    from vaisdc_mj.studies.vae.evaluation import vae_claims

    # Faster in two rounds of three, and in their median: not enough.
    (row,) = vae_claims(_timed([90.0, 90.0, 130.0], [100.0, 100.0, 100.0]))
    assert row["computation_verdict"] == "does not hold"
    assert row["step_time_ratio_vs_shifted"] == pytest.approx(0.9)
    assert row["step_time_ratio_range"] == pytest.approx([0.9, 1.3])
    (row,) = vae_claims(_timed([90.0, 95.0, 99.0], [100.0, 100.0, 100.0]))
    assert row["computation_verdict"] == "holds"
    # The single run's medians (50 against 50 us) are not what is judged.
    (row,) = vae_claims(_timed([120.0, 120.0, 120.0], [100.0, 100.0, 100.0]))
    assert row["computation_verdict"] == "does not hold"
