"""vaisdc-mj: a MuJoCo physics-validation testbed for the VAI-SDC controller."""

__version__ = "0.1.0"
