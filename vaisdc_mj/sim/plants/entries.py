"""The package's own plant entries (imported when the plant registry first needs them)."""

from __future__ import annotations

from vaisdc_mj.sim.plants import PlantEntry
from vaisdc_mj.sim.plants.mujoco_model import ChainSettings
from vaisdc_mj.sim.plants.mujoco_plant import MujocoPlant
from vaisdc_mj.sim.plants.paper import PaperPlant, PaperPlantSettings

__all__ = ["PAPER", "MUJOCO"]

PAPER = PlantEntry(
    PaperPlantSettings,
    lambda s, model: PaperPlant(model, s),
    "the paper's nonlinear ODE (the design model itself), integrated between samples",
    uses_model=True,
)
MUJOCO = PlantEntry(
    ChainSettings,
    lambda s, model: MujocoPlant(s),
    "the soft-tool chain of N hinge segments pressed by compliant tissue (models/soft_tool)",
    capabilities=frozenset({"mjmodel", "chain"}),
)
