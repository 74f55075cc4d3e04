"""Benchmark ``vaisdc-mj bench vae``.

The decoder's time per call, and VAE-MPC warm starts against MPC in iterations and step
time.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from vaisdc_mj.bench.timing import summary_us
from vaisdc_mj.controllers import make_controller
from vaisdc_mj.controllers.base import Observation
from vaisdc_mj.model.design import PaperDesignModel
from vaisdc_mj.model.params import ModelParams
from vaisdc_mj.model.provenance import environment
from vaisdc_mj.sim.plants import PaperPlant
from vaisdc_mj.sim.scenarios import get_scenario
from vaisdc_mj.sim.simulation import simulate

VAE_TARGETS = {"warm_step_over_shifted_max": 1.0, "warm_iterations_over_cold_max": 0.7}


def bench_vae(checkpoint: str, *, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Decoder time per call; iterations and step time of VAE-MPC warm against MPC, in one run.

    All QP variants replay the same observations (a closed-loop MPC run on the linear
    preset) with ``check_termination=1`` at the same tolerances.

    Long: the decoder's time and the warm against cold MPC are timed in one loop of
    interleaved rounds.
    """
    import torch

    from vaisdc_mj.controllers.decoder import load_decoder
    from vaisdc_mj.studies.vae.model import load_checkpoint

    say = progress or (lambda _m: None)
    params = ModelParams()
    sc = get_scenario("linear")
    rec = simulate(PaperPlant(params), make_controller("mpc", PaperDesignModel(params), sc.dt), sc)
    obs = [
        Observation(float(rec.t[k]), rec.z[k].copy(), float(rec.f[k])) for k in range(rec.n_steps)
    ]
    dec = load_decoder(checkpoint)
    c = np.array([*obs[10].z, obs[10].f_measured, 0.0])
    say("decoder: numpy and torch")
    np_times = []
    for _ in range(2000):
        t0 = time.perf_counter()
        dec(c)
        np_times.append(time.perf_counter() - t0)
    ck = load_checkpoint(checkpoint)
    model, norm = ck["model"], ck["norm"]
    x = torch.tensor(((c - norm["c_mean"]) / norm["c_std"])[None], dtype=torch.float32)
    th_times = []
    with torch.no_grad():
        for _ in range(500):
            t0 = time.perf_counter()
            model.decode_mean(x)
            th_times.append(time.perf_counter() - t0)
    variants = {
        "mpc_cold": ("mpc", {"check_termination": 1, "warm_start": "none"}),
        "mpc_shifted": ("mpc", {"check_termination": 1, "warm_start": "shifted"}),
        "vae_mpc_warm": ("vae-mpc", {"check_termination": 1, "checkpoint": checkpoint}),
    }
    out: dict[str, Any] = {
        "decoder_numpy": summary_us(np_times),
        "decoder_torch": summary_us(th_times),
    }
    for key, (name, ov) in variants.items():
        say(key)
        ctrl = make_controller(name, PaperDesignModel(params), sc.dt, ov)
        ctrl.reset()
        times, iters = [], []
        for o in obs:
            t0 = time.perf_counter()
            _, info = ctrl(o)
            times.append(time.perf_counter() - t0)
            iters.append(info.iterations)
        out[key] = {
            **summary_us(times),
            "iterations_mean": float(np.mean(iters)),
            "iterations_median": float(np.median(iters)),
        }
    ratios = {
        "warm_step_over_shifted": out["vae_mpc_warm"]["median_us"]
        / out["mpc_shifted"]["median_us"],
        "warm_iterations_over_cold": out["vae_mpc_warm"]["iterations_mean"]
        / out["mpc_cold"]["iterations_mean"],
        "torch_over_numpy_decoder": out["decoder_torch"]["median_us"]
        / out["decoder_numpy"]["median_us"],
    }
    met = {
        "warm_step_over_shifted_max": ratios["warm_step_over_shifted"]
        <= VAE_TARGETS["warm_step_over_shifted_max"],
        "warm_iterations_over_cold_max": ratios["warm_iterations_over_cold"]
        <= VAE_TARGETS["warm_iterations_over_cold_max"],
    }
    return {
        "benchmark": "vae",
        "results": out,
        "ratios": ratios,
        "targets": VAE_TARGETS,
        "met": met,
        "checkpoint": checkpoint,
        **environment(),
    }
