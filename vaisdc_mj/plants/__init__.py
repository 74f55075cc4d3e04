"""Plants behind one interface: the paper's ODE now, the MuJoCo chain later."""

from vaisdc_mj.plants.base import Plant, PlantState
from vaisdc_mj.plants.paper import PaperPlant, PaperPlantSettings

__all__ = ["Plant", "PlantState", "PaperPlant", "PaperPlantSettings"]
