"""The MPC dataset: per control step, the condition and the optimal control sequence.

Condition ``c = [x, theta, xdot, thetadot, f, fdot]`` (design state, measured
force and its backward-difference rate); target: the MPC's optimal sequence
``U`` (length ``Nc``), with the solver's unscaled primal and dual solution
(in the layout of the MPC's QP formulation: for the default condensed QP the
primal is ``U`` before clipping and the dual that of the input bounds; see
`controllers.mpc.MPC.last_solution`).
Episodes are randomised scenarios of both paper disturbance families; the
train/validation split is by episode. One ``.npz`` file holds the arrays; its
``config`` entry holds the generating config and the content hash of the arrays.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vaisdc_mj.model.design import PaperDesignModel
from vaisdc_mj.model.errors import ConfigError, check_choice, check_positive

__all__ = ["DatasetConfig", "make_dataset", "load_dataset", "Dataset", "CONDITION"]

CONDITION = ("x", "theta", "xdot", "thetadot", "f", "fdot")
# Episodes in which |theta| passes this are dropped: the MPC lost the tool there.
_KEEP_THETA = 0.6


@dataclass(frozen=True)
class DatasetConfig:
    """How the dataset is generated.

    Attributes:
        episodes: Number of episodes.
        seed: Seed of every random draw.
        duration: Episode length (s).
        plant: A registered plant kind (``"paper"``, ``"mujoco"``, ...).
        segments: Chain segments, for a plant that has them (None: its default).
        controller: MPC variant that labels the data.
        val_fraction: Fraction of episodes held out for validation.
    """

    episodes: int = 80
    seed: int = 0
    duration: float = 4.0
    plant: str = "paper"
    segments: int | None = None
    controller: str = "mpc"
    val_fraction: float = 0.2

    def __post_init__(self) -> None:
        if (
            isinstance(self.episodes, bool)
            or not isinstance(self.episodes, int)
            or self.episodes < 2
        ):
            raise ConfigError(f"episodes={self.episodes!r}; expected an integer >= 2")
        from vaisdc_mj.sim.plants import PLANTS, plant_options

        check_choice("plant", self.plant, PLANTS)
        plant_options(self.plant, None, {"segments": self.segments})  # checked now
        check_positive("duration", self.duration)
        if not 0 < self.val_fraction < 1:
            raise ConfigError(f"val_fraction={self.val_fraction!r}; expected in (0, 1)")


@dataclass
class Dataset:
    """A loaded dataset (arrays per step) with its config and hash."""

    condition: np.ndarray
    sequence: np.ndarray
    primal: np.ndarray
    dual: np.ndarray
    episode: np.ndarray
    val_episodes: np.ndarray
    config: dict[str, Any]
    content_hash: str

    @property
    def is_val(self) -> np.ndarray:
        """Boolean mask of validation steps."""
        return np.isin(self.episode, self.val_episodes)


def _scenarios(cfg: DatasetConfig):
    from vaisdc_mj.sim.scenarios import LinearForce, RunoutForce, Scenario

    rng = np.random.default_rng(cfg.seed)
    for k in range(cfg.episodes):
        th0 = float(rng.uniform(-0.25, 0.25))
        x0 = float(rng.uniform(-0.1, 0.1))
        if k % 2 == 0:
            force = LinearForce(a=float(rng.uniform(0.1, 0.8)), b=float(rng.uniform(0.5, 2.0)))
        else:
            force = RunoutForce.from_seed(int(rng.integers(2**31 - 1)), cfg.duration)
        yield Scenario(
            name=f"episode-{k}",
            force=force,
            initial_state=(x0, th0, 0.0, 0.0),
            duration=cfg.duration,
        )


def _hash(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for key in sorted(arrays):
        a = np.ascontiguousarray(arrays[key])
        h.update(key.encode())
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def controller_settings_record(name: str) -> dict[str, Any]:
    """The settings of the generating controller variant, as stored with the data.

    A cached dataset made with other settings (another QP formulation, say) is
    not the data the current code would make, so its users compare this record.
    """
    from vaisdc_mj.controllers import controller_settings

    return json.loads(json.dumps(asdict(controller_settings(name))))


def make_dataset(cfg: DatasetConfig, out: Path, progress=None) -> Path:
    """Run the MPC over ``cfg``'s episodes and write ``out/dataset.npz``.

    Long: the MPC's episodes and the arrays the dataset keeps are filled in one loop.
    """
    from vaisdc_mj.controllers import make_controller
    from vaisdc_mj.model.provenance import versions
    from vaisdc_mj.sim.plants import make_plant, plant_options
    from vaisdc_mj.sim.simulation import Step, simulate

    plant = make_plant(cfg.plant, plant_options(cfg.plant, None, {"segments": cfg.segments}))
    params = plant.design_params
    cond, seq, prim, dual, epi = [], [], [], [], []
    kept = 0
    for k, sc in enumerate(_scenarios(cfg)):
        ctrl = make_controller(cfg.controller, PaperDesignModel(params), sc.dt)
        ctrl.record_solution = True
        rows = []
        f_prev: list[float] = []

        def label(step: Step, ctrl=ctrl, rows=rows, f_prev=f_prev, dt=sc.dt) -> str | None:
            f = step.obs.f_measured
            fdot = (f - f_prev[0]) / dt if f_prev else 0.0
            f_prev[:] = [f]
            if step.info.status == "solved":
                w, v = ctrl.last_solution()
                rows.append(([*step.obs.z, f, fdot], step.info.plan, w, v))
            # The MPC lost the tool: not data to learn from.
            return "lost" if abs(step.state.z[1]) > _KEEP_THETA else None

        tr = simulate(plant, ctrl, sc, on_step=label)
        if tr.completed:
            for c_, u_, w_, v_ in rows:
                cond.append(c_)
                seq.append(u_)
                prim.append(w_)
                dual.append(v_)
                epi.append(kept)
            kept += 1
        if progress:
            progress(k + 1, cfg.episodes)
    arrays = {
        "condition": np.array(cond),
        "sequence": np.array(seq),
        "primal": np.array(prim),
        "dual": np.array(dual),
        "episode": np.array(epi, dtype=np.int64),
    }
    if kept < 2:
        raise ConfigError(f"only {kept} of {cfg.episodes} episodes were stabilised; no dataset")
    rng = np.random.default_rng(cfg.seed + 1)
    n_val = max(1, round(cfg.val_fraction * kept))
    arrays["val_episodes"] = np.sort(rng.choice(kept, size=n_val, replace=False))
    digest = _hash(arrays)
    meta = {
        "config": asdict(cfg),
        "content_hash": digest,
        "condition": list(CONDITION),
        "versions": versions(),
        "steps": int(len(epi)),
        "episodes_kept": kept,
        "controller_settings": controller_settings_record(cfg.controller),
    }
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "dataset.npz"
    tmp = out / ".dataset.partial.npz"
    np.savez_compressed(tmp, config=np.array(json.dumps(meta, sort_keys=True)), **arrays)
    tmp.replace(path)
    return path


def load_dataset(path: Path) -> Dataset:
    """Load a dataset written by `make_dataset`; the content hash is checked."""
    path = Path(path)
    if path.is_dir():
        path = path / "dataset.npz"
    if not path.is_file():
        raise ConfigError(f"dataset {str(path)!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # noqa: BLE001 - any unreadable file is the same user error
        raise ConfigError(f"dataset {str(path)!r} cannot be read: {e}") from None
    try:
        meta = json.loads(str(arrays.pop("config")))
    except (KeyError, ValueError):
        raise ConfigError(f"dataset {str(path)!r} has no valid config entry") from None
    digest = _hash(arrays)
    if digest != meta.get("content_hash"):
        raise ConfigError(
            f"dataset {str(path)!r} does not match its content hash (modified or corrupt)"
        )
    return Dataset(
        condition=arrays["condition"],
        sequence=arrays["sequence"],
        primal=arrays["primal"],
        dual=arrays["dual"],
        episode=arrays["episode"],
        val_episodes=arrays["val_episodes"],
        config=meta,
        content_hash=digest,
    )
