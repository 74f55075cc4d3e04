"""Shared inputs of the simulation tests: chains by rung, and the free-vibration energy check.

``chain(tissue, **fields)`` builds a `MujocoPlant`; ``undamped(tissue, **fields)`` one with
every damper off (the hinges', the tissue's), no friction and an explicit integrator below
the chain's fastest mode, MuJoCo's energy on; ``energy_gains(plant, tissue_energy,
apply_force)`` releases it and returns each step's energy gain with the scale it is judged
against (the bent tool's spring energy: what the vibration carries).
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np
import pytest

from vaisdc_mj.sim.plants.mujoco_model import ChainSettings
from vaisdc_mj.sim.plants.mujoco_plant import MujocoPlant

#: An undamped chain: every damper off, no friction, RK4 at 0.5 ms (below the fastest mode's step).
UNDAMPED = {
    "segments": 5,
    "damping_ratio": 0.0,
    "tissue_friction": 0.0,
    "integrator": "RK4",
    "timestep": 0.0005,
}


@pytest.fixture
def chain() -> Callable[..., MujocoPlant]:
    def make(tissue: str = "axial", **fields) -> MujocoPlant:
        return MujocoPlant(ChainSettings(tissue=tissue, **fields))

    return make


@pytest.fixture
def undamped(chain) -> Callable[..., MujocoPlant]:
    def make(tissue: str, **fields) -> MujocoPlant:
        p = chain(tissue, **{**UNDAMPED, **fields})
        p.model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
        return p

    return make


@pytest.fixture
def energy_gains() -> Callable[..., tuple[np.ndarray, float]]:
    def run(
        p: MujocoPlant,
        tissue_energy: Callable[[], float],
        apply_force: Callable[[], None],
        seconds: float = 2.0,
    ) -> tuple[np.ndarray, float]:
        # The plant set in its released state by the caller; the energy is MuJoCo's
        # (kinetic and the joints' springs) plus the tissue's that MuJoCo does not count.
        m, d = p.model, p.data

        def energy() -> float:
            mujoco.mj_energyPos(m, d)
            mujoco.mj_energyVel(m, d)
            return float(d.energy[0] + d.energy[1]) + tissue_energy()

        e0 = energy()
        scale = float(d.energy[0])
        gains = []
        for _ in range(int(seconds / m.opt.timestep)):
            apply_force()
            mujoco.mj_step(m, d)
            gains.append(energy() - e0)
        return np.array(gains), scale

    return run
