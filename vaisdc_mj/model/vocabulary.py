"""The names a config or the command line uses for the chain's variants.

Kept apart from the chain's builder (`vaisdc_mj.sim.plants.mujoco_model`, which imports
MuJoCo) so that the command line parses and refuses without importing it.
"""

from __future__ import annotations

__all__ = [
    "TISSUE_MODES",
    "TISSUE_ALIASES",
    "BASES",
    "INTEGRATORS",
    "MAX_SEGMENTS",
    "DESIGN_KINDS",
]

#: Tissue rungs: ``axial`` (the paper's: a frictionless face as wide as any run, so the
#: force stays along the tool axis wherever the base goes), ``fixed`` (the block stays
#: where the world puts it; the tip slides on its face with Coulomb friction or sticks)
#: and ``ideal`` (no tissue body: ``f`` applied at the tip along the undeflected axis).
#: ``elastic``: an anchored tissue the tip indents (Sneddon's sphere, Mindlin's lateral
#: stiffness), driven by displacement, so the force the tool feels depends on where its
#: tip is. ``contact`` is the old name of ``axial``.
TISSUE_MODES = ("axial", "fixed", "elastic", "ideal")
TISSUE_ALIASES = {"contact": "axial"}
#: Base hinge conditions: ``clamped`` (the default: the beam's root, ``2 EI / h``) or
#: ``free`` (stiffness 0: the paper's assumption of a freely deflecting tool).
BASES = ("clamped", "free")
INTEGRATORS = ("RK4", "implicitfast", "implicit", "Euler")
#: The most hinge segments a chain may have.
MAX_SEGMENTS = 50
#: The kinds of design model (`vaisdc_mj.model.design_files.DESIGN_MODELS`' keys, tested equal),
#: for ``vaisdc-mj list`` without numpy or scipy.
DESIGN_KINDS = ("paper", "identified", "linearized", "full-state", "model-set", "history")
