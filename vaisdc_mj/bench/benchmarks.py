"""Benchmarks (``vaisdc-mj bench ...``): speed targets live here, not in tests.

``bench mpc`` measures, in one run and on one machine, the time of one control
step for the OSQP LTV-MPC (force preview, so ``A_k`` varies along the
horizon; the default condensed QP, and the sparse one beside it), the scipy baseline (finite-difference and exact gradients), LQR, and
OSQP's own floor (a solve started at the exact solution of the same problem).
Every controller replays the same recorded sequence of observations from a
closed-loop run, so all see the same problems; the closed-loop wall time of a
10 s MPC run on the paper plant is measured too. Medians and ratios are what
count on a shared, noisy machine.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from vaisdc_mj.controllers import make_controller
from vaisdc_mj.controllers.base import Observation
from vaisdc_mj.controllers.mpc import MPC
from vaisdc_mj.model.design import PaperDesignModel
from vaisdc_mj.model.params import ModelParams
from vaisdc_mj.model.provenance import environment
from vaisdc_mj.sim.metrics import compute_metrics
from vaisdc_mj.sim.plants import PaperPlant
from vaisdc_mj.sim.scenarios import get_scenario
from vaisdc_mj.sim.simulation import simulate

__all__ = ["bench_mpc", "bench_sim", "bench_flex", "TARGETS", "SIM_TARGETS", "FLEX_TARGETS"]

TARGETS = {
    "osqp_step_median_us_max": 60.0,
    # The active-set step at most this fraction of the OSQP condensed step, same run.
    "daqp_over_osqp_max": 0.5,
    # Every replayed DAQP plan within this of the exact box-QP optimum (bvls), N.
    "daqp_exact_error_max_n": 1e-6,
    "speedup_vs_scipy_min": 30.0,
    "closed_loop_10s_max_s": 0.2,
    # The Kalman filter in front of the MPC (mpc-kf) adds at most this to its step, same run.
    "kf_over_mpc_max": 1.3,
}


def _stats(samples: list[float]) -> dict[str, float]:
    a = np.asarray(samples) * 1e6
    return {
        "median_us": float(np.median(a)),
        "p99_us": float(np.percentile(a, 99)),
        "n": int(a.size),
    }


def _iterations(ctrl, observations: list[Observation]) -> float:
    ctrl.reset()
    return float(np.median([ctrl(o)[1].iterations for o in observations]))


def exact_plan(ctrl) -> np.ndarray:
    """The exact optimum of the box QP now in a condensed-form MPC, by bounded least squares.

    An independent method (scipy's bvls on the Cholesky factor of the condensed
    Hessian), against which both solvers' plans are checked.
    """
    from scipy.optimize import lsq_linear

    form = ctrl._form
    n = form.n
    rows = np.concatenate([np.arange(j + 1) for j in range(n)])
    cols = np.concatenate([np.full(j + 1, j) for j in range(n)])
    H = np.zeros((n, n))
    H[rows, cols] = form._P_data
    H = H + np.triu(H, 1).T
    L = np.linalg.cholesky(H)
    lo, hi = ctrl.settings.u_min / form.D, ctrl.settings.u_max / form.D
    r = lsq_linear(L.T, -np.linalg.solve(L, form._q), bounds=(lo, hi), method="bvls", tol=1e-14)
    return form.D * r.x


def _exactness(params: ModelParams, dt: float, observations: list[Observation]) -> dict[str, float]:
    """Largest distance (N) of each solver's replayed plans from the exact box-QP optimum."""
    out = {}
    for solver in ("osqp", "daqp"):
        c = make_controller("mpc-preview", PaperDesignModel(params), dt, {"solver": solver})
        c.reset()
        worst = 0.0
        for o in observations:
            _, info = c(o)
            worst = max(worst, float(np.max(np.abs(info.plan - exact_plan(c)))))
        out[f"{solver}_max"] = worst
    return out


def _replay(ctrl, observations: list[Observation], repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        ctrl.reset()
        for obs in observations:
            t0 = time.perf_counter()
            ctrl(obs)
            out.append(time.perf_counter() - t0)
    return out


def bench_mpc(
    *, repeats: int = 3, scipy_steps: int = 100, progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Run the MPC benchmark and return its JSON-ready record.

    Long: every MPC formulation and solver timed in one interleaved loop, so that their
    ratios come from the same moments of a noisy machine; split, the rounds would no longer
    interleave.
    """
    say = progress or (lambda _m: None)
    params = ModelParams()
    sc = get_scenario("linear")
    dt = sc.dt
    say("recording observations (mpc-preview on the linear preset)")
    rec = simulate(
        PaperPlant(params), make_controller("mpc-preview", PaperDesignModel(params), dt), sc
    )
    fs = sc.force.values(rec.t[0] + dt * np.arange(len(rec.t) + 10))
    obs = [
        Observation(
            t=float(rec.t[k]),
            z=rec.z[k].copy(),
            f_measured=float(rec.f[k]),
            f_preview=fs[k : k + 10],
        )
        for k in range(rec.n_steps)
    ]
    results: dict[str, Any] = {}
    osqp_ctrl = make_controller("mpc-preview", PaperDesignModel(params), dt, {"solver": "osqp"})
    say(f"osqp ltv-mpc ({osqp_ctrl.settings.formulation} QP)")
    results["osqp_mpc"] = _stats(_replay(osqp_ctrl, obs, repeats))
    results["osqp_mpc"]["iterations_median"] = _iterations(osqp_ctrl, obs)
    say("osqp ltv-mpc, sparse QP (states as variables)")
    sparse = make_controller("mpc-preview", PaperDesignModel(params), dt, {"formulation": "sparse"})
    results["osqp_mpc_sparse"] = _stats(_replay(sparse, obs, repeats))
    results["osqp_mpc_sparse"]["iterations_median"] = _iterations(sparse, obs)
    say("osqp ltv-mpc through the public osqp API")
    pub = MPC(params, dt, osqp_ctrl.settings, fast_osqp=False)
    results["osqp_mpc_public_api"] = _stats(_replay(pub, obs, repeats))

    say("osqp floor (solve started at the exact solution)")
    floor = []
    ctrl = make_controller("mpc-preview", PaperDesignModel(params), dt, {"solver": "osqp"})
    for o in obs:
        ctrl(o)
        qp = ctrl._qp
        t0 = time.perf_counter()
        qp.solve()
        floor.append(time.perf_counter() - t0)
    results["osqp_floor"] = _stats(floor)

    for warm in ("previous", "shifted", "none"):
        say(f"daqp ltv-mpc (active set, warm start {warm})")
        dq = make_controller(
            "mpc-preview", PaperDesignModel(params), dt, {"solver": "daqp", "warm_start": warm}
        )
        key = "daqp_mpc" if warm == "previous" else f"daqp_mpc_{warm}"
        results[key] = _stats(_replay(dq, obs, repeats))
        results[key]["iterations_median"] = _iterations(dq, obs)
    say("daqp floor (its bare solve, the data already written)")
    floor = []
    dq = make_controller("mpc-preview", PaperDesignModel(params), dt, {"solver": "daqp"})
    for o in obs:
        dq(o)
        t0 = time.perf_counter()
        dq._qp.model.solve()
        floor.append(time.perf_counter() - t0)
    results["daqp_floor"] = _stats(floor)
    say("exactness: both solvers against the bounded least-squares optimum")
    results["exact_error_n"] = _exactness(params, dt, obs)

    say("lqr")
    results["lqr"] = _stats(
        _replay(make_controller("lqr", PaperDesignModel(params), dt), obs, repeats)
    )

    say("the observer: mpc-kf against mpc, measured force, interleaved rounds")
    measured = [Observation(t=o.t, z=o.z, f_measured=o.f_measured) for o in obs]
    plain = make_controller("mpc", PaperDesignModel(params), dt)
    kf = make_controller("mpc-kf", PaperDesignModel(params), dt)
    rounds: dict[str, list[float]] = {"mpc_measured": [], "mpc_kf": []}
    ratio_rounds = []
    for _ in range(repeats):
        a, b = _replay(plain, measured, 1), _replay(kf, measured, 1)
        rounds["mpc_measured"] += a
        rounds["mpc_kf"] += b
        ratio_rounds.append(float(np.median(b) / np.median(a)))
    for key, samples in rounds.items():
        results[key] = _stats(samples)
    results["kf_over_mpc_rounds"] = ratio_rounds

    step = max(1, len(obs) // scipy_steps)
    sub = obs[::step]
    for grad in ("finite-difference", "exact"):
        say(f"scipy baseline ({grad} gradient, {len(sub)} steps)")
        c = make_controller(
            "mpc-scipy", PaperDesignModel(params), dt, {"force_model": "preview", "gradient": grad}
        )
        results[f"scipy_mpc_{grad.replace('-', '_')}"] = _stats(_replay(c, sub, 1))

    say("closed loop: 10 s, mpc on the paper plant")
    walls = []
    for _ in range(repeats):
        c = make_controller("mpc", PaperDesignModel(params), dt)
        t0 = time.perf_counter()
        simulate(PaperPlant(params), c, sc)
        walls.append(time.perf_counter() - t0)
    results["closed_loop_10s_mpc_s"] = {"median_s": float(np.median(walls)), "runs": walls}

    med = results["osqp_mpc"]["median_us"]
    ratios = {
        "scipy_fd_over_osqp": results["scipy_mpc_finite_difference"]["median_us"] / med,
        "scipy_exact_over_osqp": results["scipy_mpc_exact"]["median_us"] / med,
        "osqp_over_floor": med / results["osqp_floor"]["median_us"],
        "public_api_over_fast": results["osqp_mpc_public_api"]["median_us"] / med,
        "sparse_over_condensed": results["osqp_mpc_sparse"]["median_us"] / med,
        "daqp_over_osqp": results["daqp_mpc"]["median_us"] / med,
        "daqp_p99_over_osqp_p99": results["daqp_mpc"]["p99_us"] / results["osqp_mpc"]["p99_us"],
        "daqp_over_floor": results["daqp_mpc"]["median_us"] / results["daqp_floor"]["median_us"],
        "kf_over_mpc": results["mpc_kf"]["median_us"] / results["mpc_measured"]["median_us"],
    }
    checks = {
        "osqp_step_median_us_max": med <= TARGETS["osqp_step_median_us_max"],
        "speedup_vs_scipy_min": ratios["scipy_fd_over_osqp"] >= TARGETS["speedup_vs_scipy_min"],
        "speedup_vs_scipy_exact_gradient_min": ratios["scipy_exact_over_osqp"]
        >= TARGETS["speedup_vs_scipy_min"],
        "closed_loop_10s_max_s": results["closed_loop_10s_mpc_s"]["median_s"]
        <= TARGETS["closed_loop_10s_max_s"],
        "daqp_over_osqp_max": ratios["daqp_over_osqp"] <= TARGETS["daqp_over_osqp_max"],
        "daqp_exact_error_max_n": results["exact_error_n"]["daqp_max"]
        <= TARGETS["daqp_exact_error_max_n"],
        "kf_over_mpc_max": ratios["kf_over_mpc"] <= TARGETS["kf_over_mpc_max"],
    }
    return {
        "benchmark": "mpc",
        "results": results,
        "ratios": ratios,
        "targets": TARGETS,
        "met": checks,
        "setup": {
            "scenario": sc.to_dict(),
            "force_model": "preview",
            "replayed_steps": len(obs),
            "repeats": repeats,
            "mpc_settings": {
                **{
                    k: getattr(osqp_ctrl.settings, k)
                    for k in (
                        "horizon",
                        "formulation",
                        "eps_abs",
                        "eps_rel",
                        "check_termination",
                        "warm_start",
                    )
                },
                "rho": osqp_ctrl.rho,
            },
        },
        **environment(),
    }


#: The default physics (the MJCF's integrator and step) must run the closed loop at least 10x
#: faster than real time at N = 10; 200x is the stretch goal over any physics preset.
SIM_TARGETS = {"rtf_mpc_contact_n10_min": 200.0, "rtf_default_physics_n10_min": 10.0}


#: The elastic rung's physics may cost at most this many times the fixed rung's per step.
ELASTIC_COST_GOAL = 1.5


def _elastic_over_fixed(rows: dict[str, Any]) -> dict[str, Any] | None:
    # The fixed rung's physics steps per second over the elastic rung's (N = 10): bare
    # mj_step and each closed loop, from the same run; the goal is at most 1.5.
    el, fx = rows.get("N10-elastic"), rows.get("N10-fixed")
    if el is None or fx is None:
        return None
    ratios = {"bare_mj_step": fx["bare_mj_step_per_s"] / el["bare_mj_step_per_s"]}
    for name, loop in el["closed_loop"].items():
        ratios[name] = fx["closed_loop"][name]["physics_steps_per_s"] / loop["physics_steps_per_s"]
    return {
        "ratios": ratios,
        "goal_max": ELASTIC_COST_GOAL,
        "met": all(r <= ELASTIC_COST_GOAL for r in ratios.values()),
    }


def bench_sim(
    *,
    segments: tuple[int, ...] = (1, 5, 10, 20),
    repeats: int = 3,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Physics steps per second and closed-loop real-time factors on the MuJoCo plant.

    Long: one row per chain and rung, each timing bare physics and both closed loops in the
    same run, so that every ratio is taken at one moment.
    """
    import mujoco

    from vaisdc_mj.sim.plants.mujoco_model import ChainSettings
    from vaisdc_mj.sim.plants.mujoco_plant import MujocoPlant

    say = progress or (lambda _m: None)
    sc = get_scenario("linear")
    rows: dict[str, Any] = {}
    cases = [(f"N{N}", N, {}) for N in segments]
    # The faster physics preset, for the target row (N = 10).
    cases.append(("N10-implicitfast-5ms", 10, {"integrator": "implicitfast", "timestep": 0.005}))
    cases.append(("N10-fixed", 10, {"tissue": "fixed"}))  # a row per tissue rung
    cases.append(("N10-elastic", 10, {"tissue": "elastic"}))
    for key, N, extra in cases:
        say(f"{key}")
        plant = MujocoPlant(ChainSettings(segments=N, **{"tissue": "axial", **extra}))
        m, d = plant.model, plant.data
        n_steps = 5000
        bare = []
        for _ in range(repeats):
            mujoco.mj_resetData(m, d)
            d.ctrl[plant.layout.press] = 1.0
            t0 = time.perf_counter()
            mujoco.mj_step(m, d, nstep=n_steps)
            bare.append(n_steps / (time.perf_counter() - t0))
        loops = {}
        for name in ("lqr", "mpc"):
            walls, ctrl_share = [], []
            for _ in range(repeats):
                ctrl = make_controller(name, plant.design_model, sc.dt)
                t0 = time.perf_counter()
                tr = simulate(plant, ctrl, sc)
                wall = time.perf_counter() - t0
                walls.append(wall)
                ctrl_share.append(float(np.sum(tr.step_time)) / wall)
            w = float(np.median(walls))
            steps_per_s = sc.n_steps * round(sc.dt / m.opt.timestep) / w
            loops[name] = {
                "wall_s": w,
                "real_time_factor": sc.duration / w,
                "physics_steps_per_s": steps_per_s,
                # The closed loop's physics rate against bare mj_step in the same run.
                "over_bare_mj_step": float(np.median(bare)) / steps_per_s,
                "controller_share": float(np.median(ctrl_share)),
                "completed": tr.completed,
                "termination": tr.termination,
            }
        rows[key] = {
            "segments": N,
            "tissue": plant.settings.tissue,
            "timestep": float(m.opt.timestep),
            "integrator": mujoco.mjtIntegrator(m.opt.integrator).name,
            "bare_mj_step_per_s": float(np.median(bare)),
            "closed_loop": loops,
        }
    # The target is judged on completed runs only: a run that ended early (a MuJoCo
    # warning, a collapse) simulated less and would look faster than it is.
    judged = {
        k: r["closed_loop"]["mpc"]["real_time_factor"]
        for k, r in rows.items()
        if r["segments"] == 10 and r["tissue"] == "axial" and r["closed_loop"]["mpc"]["completed"]
    }
    rtf = max(judged.values(), default=None)
    best = None if rtf is None else next(k for k, v in judged.items() if v == rtf)
    default = rows.get("N10", {}).get("closed_loop", {})
    # The slower of LQR and MPC on the template's physics, completed runs only.
    rtf_default = (
        min(v["real_time_factor"] for v in default.values())
        if default and all(v["completed"] for v in default.values())
        else None
    )
    elastic = _elastic_over_fixed(rows)
    return {
        "benchmark": "sim",
        "scenario": "linear",
        "tissue": "axial (each row names its rung)",
        "elastic_over_fixed": elastic,
        "results": rows,
        "targets": SIM_TARGETS,
        "judged_on": {"rtf_mpc_contact_n10_min": best, "rtf_default_physics_n10_min": "N10"},
        "not_judged": sorted(
            k
            for k, r in rows.items()
            if r["segments"] == 10
            and r["tissue"] == "axial"
            and not r["closed_loop"]["mpc"]["completed"]
        ),
        "met": {
            "rtf_mpc_contact_n10_min": None
            if rtf is None
            else rtf >= SIM_TARGETS["rtf_mpc_contact_n10_min"],
            "rtf_default_physics_n10_min": None
            if rtf_default is None
            else rtf_default >= SIM_TARGETS["rtf_default_physics_n10_min"],
        },
        "rtf_default_physics_n10": rtf_default,
        **environment(),
    }


RENDER_TARGETS = {"fps_640x480_egl_min": 60.0, "clip_10s_30fps_3panel_max_s": 30.0}


def bench_render(
    *, repeats: int = 1, progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Render benchmark, each backend in its own process (see `vaisdc_mj.bench.render_bench`)."""
    import json
    import subprocess
    import sys

    from vaisdc_mj.sim import gl

    say = progress or (lambda _m: None)
    results: dict[str, Any] = {}
    for backend in gl.BACKENDS:
        if not gl.backend_available(backend):
            results[backend] = {"available": False, "install": gl.PACKAGES[backend]}
            continue
        say(f"backend {backend}")
        env = gl.subprocess_env(backend)
        r = subprocess.run(
            [sys.executable, "-m", "vaisdc_mj.bench.render_bench"],
            env=env,
            capture_output=True,
            text=True,
        )
        if r.returncode != 0:
            results[backend] = {"available": True, "error": r.stderr.strip().splitlines()[-1:]}
            continue
        results[backend] = {"available": True, **json.loads(r.stdout.strip().splitlines()[-1])}
    egl = results.get("egl", {})
    met = {
        "fps_640x480_egl_min": egl.get("fps", {}).get("640x480", 0.0)
        >= RENDER_TARGETS["fps_640x480_egl_min"],
        "clip_10s_30fps_3panel_max_s": egl.get("clip_10s_30fps_3panel_wall_s", 1e9)
        <= RENDER_TARGETS["clip_10s_30fps_3panel_max_s"],
    }
    return {
        "benchmark": "render",
        "results": results,
        "targets": RENDER_TARGETS,
        "met": met,
        **environment(),
    }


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
        "decoder_numpy": _stats(np_times),
        "decoder_torch": _stats(th_times),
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
            **_stats(times),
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


SWEEP_TARGETS = {"two_over_one_workers_min": 1.7, "dask_over_local_min": 0.85}


def bench_sweep(
    *, runs: int = 24, repeats: int = 1, progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Sweep throughput (runs/s) on 1 and 2 local workers and through a Dask LocalCluster.

    The Dask target is checked on warm workers (``dask_2``); ``dask_2_cold`` is the
    first pass on a fresh cluster.

    Long: the three schedulers (1 and 2 local workers, Dask) run the same sweep back to
    back, one record.
    """
    import tempfile
    from pathlib import Path

    from distributed import LocalCluster

    from vaisdc_mj.studies.runs.sweep import run_sweep

    say = progress or (lambda _m: None)
    cfgs = [
        {
            "controller": "lqr",
            "seed": k,
            "plant": {"kind": "mujoco", "segments": 3, "tissue": "ideal"},
            "scenario": {"preset": "runout", "duration": 2.0},
        }
        for k in range(runs)
    ]
    out: dict[str, Any] = {"runs": runs}
    with tempfile.TemporaryDirectory() as tmp:
        for key, kw in (("local_1", {"workers": 1}), ("local_2", {"workers": 2})):
            say(key)
            t0 = time.perf_counter()
            run_sweep(cfgs, Path(tmp) / f"{key}.sqlite", **kw)
            out[key] = runs / (time.perf_counter() - t0)
        # The local pool forks from this warm process; Dask workers start cold (imports,
        # compiled kernels, model caches). The first pass on a fresh cluster measures that
        # cold start; the second, the same sweep on the now warm workers: a long-lived
        # cluster's throughput, the fair match for the forked pool. Both are reported.
        with LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cl:
            for key in ("dask_2_cold", "dask_2"):
                say(f"dask LocalCluster, 2 workers ({'cold' if key.endswith('cold') else 'warm'})")
                t0 = time.perf_counter()
                run_sweep(cfgs, Path(tmp) / f"{key}.sqlite", scheduler=cl.scheduler_address)
                out[key] = runs / (time.perf_counter() - t0)
    ratios = {
        "two_over_one_workers": out["local_2"] / out["local_1"],
        "dask_over_local": out["dask_2"] / out["local_2"],
        "dask_cold_over_local": out["dask_2_cold"] / out["local_2"],
    }
    met = {
        "two_over_one_workers_min": ratios["two_over_one_workers"]
        >= SWEEP_TARGETS["two_over_one_workers_min"],
        "dask_over_local_min": ratios["dask_over_local"] >= SWEEP_TARGETS["dask_over_local_min"],
    }
    return {
        "benchmark": "sweep",
        "results": {"runs_per_s": out},
        "ratios": ratios,
        "targets": SWEEP_TARGETS,
        "met": met,
        **environment(),
    }


EVAL_TARGETS = {
    "eval_1000_episodes_max_s": 60.0,
    "batch_over_single_rate_min": 1.8,
    "suite_3x200_episodes_max_s": 60.0,
    "batch_over_floor_max": 1.2,
}


def _physics_floor(plant: Any, scenarios: list) -> float:
    """Wall time of the physics alone for ``scenarios``: the same rows, steps and threads.

    A fresh ``mujoco.batch.Batch`` over every CPU, each row in its episode's initial
    state with the press at 1 N, stepped all its physics steps in one call: no
    controller, force profile, observer or recording. The batched evaluation's wall time
    over this is its cost above the engine's own.
    """
    import mujoco

    m, lay = plant.model, plant.layout
    b = mujoco.batch.Batch(m, len(scenarios), 0, persistent=True)
    rows = {name: b.bind(name) for name in ("qpos", "qvel", "ctrl")}
    for i, sc in enumerate(scenarios):
        plant.reset(sc)
        for name, arr in rows.items():
            arr[i] = getattr(plant.data, name)
    rows["ctrl"][:, lay.press] = -1.0 / lay.press_gear
    steps = round(scenarios[0].duration / plant.timestep)
    t0 = time.perf_counter()
    b.step(None, steps, 0)
    return time.perf_counter() - t0


def _eval_scenarios(n: int, seed: int, duration: float) -> list:
    from vaisdc_mj.sim.scenarios import RunoutForce, Scenario

    rng = np.random.default_rng(seed)
    return [
        Scenario(
            name=f"episode-{i}",
            force=RunoutForce.from_seed(int(rng.integers(2**31 - 1)), duration),
            initial_state=(0.0, float(rng.uniform(-0.15, 0.15)), 0.0, 0.0),
            duration=duration,
        )
        for i in range(n)
    ]


#: The suite benchmark's task: the short chain it has always timed (the tasks' default is
#: now N = 10), with the base named rather than left to the default.
_SUITE_BENCH = {"segments": 1, "base": "clamped"}


def _bench_suite_eval(episodes: int, say: Callable[[str], None]) -> dict[str, Any]:
    import json
    import os

    from vaisdc_mj.studies.runs.evaluate import evaluate_many

    names, workers = ("pid", "lqr", "mpc"), os.cpu_count() or 1
    few = max(1, episodes // 10)
    say(f"suite: {len(names)} x {few} episodes one at a time, {workers} workers")
    t0 = time.perf_counter()
    kw = dict(_SUITE_BENCH)
    one, _ = evaluate_many(
        "soft_tool",
        "runout_force",
        names,
        episodes=few,
        workers=workers,
        batch=False,
        task_kwargs=kw,
    )
    t_one = time.perf_counter() - t0
    say(f"suite: {len(names)} x {episodes} episodes batched, {workers} workers")
    t0 = time.perf_counter()
    many, _ = evaluate_many(
        "soft_tool", "runout_force", names, episodes=episodes, workers=workers, task_kwargs=kw
    )
    t_many = time.perf_counter() - t0
    same = all(
        json.dumps(one["controllers"][n]["per_episode"], sort_keys=True)
        == json.dumps(many["controllers"][n]["per_episode"][:few], sort_keys=True)
        for n in names
    )
    return {
        "task": f"soft_tool/runout_force (N = {kw['segments']}, {kw['base']} base, contact, 10 s)",
        "controllers": list(names),
        "workers": workers,
        "episodes_per_controller": episodes,
        "batched_wall_s": t_many,
        "batched_episodes_per_s": len(names) * episodes / t_many,
        "one_at_a_time_episodes_per_controller": few,
        "one_at_a_time_episodes_per_s": len(names) * few / t_one,
        "identical": bool(same),
        "return_iqm": {n: many["controllers"][n]["return"]["iqm"] for n in names},
    }


def bench_eval(
    *,
    repeats: int = 1,
    episodes: int = 1000,
    single_episodes: int = 40,
    suite_episodes: int = 200,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Episodes per second: batched against one at a time, in the same run.

    The N = 10 contact chain: ``episodes`` randomised 10 s runout episodes run batched
    (every CPU) and ``single_episodes`` of them one at a time, for the ratio of rates;
    LQR (the physics-bound case) and MPC. The episodes are split into ``repeats``
    rounds, each a one-at-a-time share and then its batched share back to back, so
    that the machine's drift affects both sides of each round's ratio alike; the
    ratio reported is the median over the rounds. The suite task: `evaluate` of PID,
    LQR and MPC on ``soft_tool/runout_force`` with ``suite_episodes`` each, batched on
    a pool of every CPU, against a tenth of them one at a time through the
    dm_control environment on the same pool (the issue's evaluation command). Each
    round's batch is also timed against its physics floor (`_physics_floor`).

    Long: batched and one-at-a-time evaluation interleaved round by round against their
    floor; the rounds must stay in one loop for the ratios to be fair.
    """
    import os

    from vaisdc_mj.sim.batch import simulate_batch
    from vaisdc_mj.sim.plants import make_plant, plant_settings

    say = progress or (lambda _m: None)
    settings = plant_settings("mujoco", {"segments": 10})
    plant = make_plant("mujoco", settings)
    scs = _eval_scenarios(episodes, 0, 10.0)
    rounds = max(1, min(repeats, single_episodes, episodes))
    cut_b = np.linspace(0, episodes, rounds + 1).round().astype(int)
    cut_s = np.linspace(0, single_episodes, rounds + 1).round().astype(int)
    results: dict[str, Any] = {}
    for name in ("lqr", "mpc"):
        t_single = t_batch = t_floor = 0.0
        n_single, same, stable, ratios_r, floor_r = 0, True, [], [], []
        for r in range(rounds):
            part = scs[cut_b[r] : cut_b[r + 1]]
            ns = min(int(cut_s[r + 1] - cut_s[r]), len(part))
            say(f"{name}, round {r + 1}/{rounds}: {ns} episodes one at a time, {len(part)} batched")
            t0 = time.perf_counter()
            single = [
                simulate(plant, make_controller(name, plant.design_model, 0.02), sc)
                for sc in part[:ns]
            ]
            ts = time.perf_counter() - t0
            t0 = time.perf_counter()
            ctrls = [make_controller(name, plant.design_model, 0.02) for _ in part]
            batch = simulate_batch(settings, ctrls, part)
            tb = time.perf_counter() - t0
            t_single, t_batch, n_single = t_single + ts, t_batch + tb, n_single + ns
            ratios_r.append((len(part) / tb) / (ns / ts))
            tf = _physics_floor(plant, part)
            t_floor += tf
            floor_r.append(tb / tf)
            same = same and all(
                np.array_equal(a.z, b.z) and np.array_equal(a.u, b.u)
                for a, b in zip(single, batch, strict=False)
            )
            stable += [compute_metrics(tr)["stable"] for tr in batch]
        results[name] = {
            "single_episodes_per_s": n_single / t_single,
            "batch_episodes_per_s": episodes / t_batch,
            "batch_wall_s": t_batch,
            "episodes": episodes,
            "rounds": rounds,
            "round_ratios": ratios_r,
            "physics_floor_s": t_floor,
            "round_batch_over_floor": floor_r,
            "identical_to_single": bool(same),
            "stable_fraction": float(np.mean(stable)),
        }
    ratios = {
        f"{n}_batch_over_single": float(np.median(r["round_ratios"])) for n, r in results.items()
    }
    for n, r in list(results.items()):
        ratios[f"{n}_batch_over_physics_floor"] = float(np.median(r["round_batch_over_floor"]))
    suite = _bench_suite_eval(suite_episodes, say)
    ratios["suite_batched_over_one_at_a_time"] = (
        suite["batched_episodes_per_s"] / suite["one_at_a_time_episodes_per_s"]
    )
    met = {
        "eval_1000_episodes_max_s": results["lqr"]["batch_wall_s"] * 1000 / episodes
        <= EVAL_TARGETS["eval_1000_episodes_max_s"],
        # The 1.8x is the N = 10 chain's, with LQR and with MPC (not the suite's).
        "batch_over_single_rate_min": min(
            ratios["lqr_batch_over_single"], ratios["mpc_batch_over_single"]
        )
        >= EVAL_TARGETS["batch_over_single_rate_min"],
        "identical": all(r["identical_to_single"] for r in results.values()) and suite["identical"],
        # The LQR's: the physics-bound case (an MPC step costs more than the physics).
        "batch_over_floor_max": ratios["lqr_batch_over_physics_floor"]
        <= EVAL_TARGETS["batch_over_floor_max"],
        "suite_3x200_episodes_max_s": suite["batched_wall_s"] * 600 / (3 * suite_episodes)
        <= EVAL_TARGETS["suite_3x200_episodes_max_s"],
    }
    results["suite"] = suite
    return {
        "benchmark": "eval",
        "results": results,
        "ratios": ratios,
        "targets": EVAL_TARGETS,
        "met": met,
        "setup": {
            "plant": "mujoco N = 10, contact, the MJCF's integrator and step",
            "cpus": os.cpu_count(),
            "duration_s": 10.0,
        },
        **environment(),
    }


#: The deformable block's goals (issue: a flex rung): Hertz within 10% and the physics
#: at least as fast as real time, at one mesh.
FLEX_TARGETS = {"hertz_error_max": 0.10, "real_time_factor_min": 1.0}


def bench_flex(
    *,
    finest: tuple[float, ...] = (0.004, 0.003, 0.002, 0.0015),
    forces: tuple[float, ...] = (0.05, 0.1, 0.15),
    repeats: int = 1,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """A flex tissue block's error against contact mechanics, and its cost, per mesh.

    Per mesh (the finest edge at the contact point; the scene's growth away from it):
    the tip sphere's indentation at rest against Hertz at ``forces`` (small
    indentations: ``delta / R <= 0.1`` at the scene's E), the force error that
    indentation implies (``(delta / delta_Hertz)^(3/2) - 1``), degrees of freedom, ms per
    2 ms physics step and the real-time factor, with MuJoCo's warnings. Beside it: the
    block's material against ``E A / H`` under a flat frictionless press (``nu = 0``,
    where that is exact), the same indentation with a soft contact (MuJoCo's usual
    ``solref``), and the RK4 and Euler integrators, which flex elasticity in MuJoCo 4
    does not support implicitly.

    Long: one flex mesh per row, each built, pressed at three forces and timed; the checks
    against Hertz and the flat press read the same runs.
    """
    from dataclasses import asdict, replace

    from vaisdc_mj.sim.plants.flex_block import flat_press, flex_block, indentation

    say = progress or (lambda _m: None)
    block = flex_block()
    rows = []

    def row(label: str, probes, **extra: Any) -> dict[str, Any]:
        ratios = [p.ratio for p in probes]
        f_err = [abs(r**-1.5 - 1.0) if np.isfinite(r) and r > 0 else math.inf for r in ratios]
        ms = float(np.median([p.ms_per_step for p in probes]))
        return {
            "case": label,
            **extra,
            "dof": probes[0].dof,
            "delta_over_hertz": ratios,
            "force_error_max": max(f_err),
            "ms_per_step": ms,
            "real_time_factor": 2.0 / ms if ms > 0 else None,
            "warnings": sum(p.warnings for p in probes),
            "settled": all(p.settled for p in probes),
        }

    for fin in finest:
        b = replace(block, finest=fin)
        say(f"flex mesh, finest edge {fin * 1e3:g} mm")
        best = None
        for _ in range(repeats):
            r = row(f"finest {fin * 1e3:g} mm", indentation(b, forces), finest=fin)
            best = r if best is None or r["ms_per_step"] < best["ms_per_step"] else best
        rows.append(best)
    say("flex: soft contact, RK4, Euler")
    soft = replace(block, contact_solref=(0.002, 1.0))
    rows.append(
        row("soft contact (solref 0.002 1)", indentation(soft, forces), finest=block.finest)
    )
    for integ in ("RK4", "Euler"):
        rows.append(
            row(
                f"{integ}, 1 ms",
                indentation(block, forces, timestep=0.001, integrator=integ),
                finest=block.finest,
            )
        )
    material = {}
    for nu in (0.0, block.poisson):
        p = flat_press(replace(block, poisson=nu), 0.5)
        material[f"nu={nu:g}"] = {
            "stiffness_over_EA_H": 1.0 / p.ratio,
            "settled": p.settled,
            "warnings": p.warnings,
        }
    ok = [r for r in rows if r["case"].startswith("finest")]
    met = any(
        r["force_error_max"] <= FLEX_TARGETS["hertz_error_max"]
        and (r["real_time_factor"] or 0) >= FLEX_TARGETS["real_time_factor_min"]
        for r in ok
    )
    return {
        "benchmark": "flex",
        "block": asdict(block),
        "forces": list(forces),
        "results": {"meshes": rows, "flat_press": material},
        "targets": FLEX_TARGETS,
        "met": {"hertz_and_real_time_at_one_mesh": met},
        **environment(),
    }
