"""Physical parameters of the paper's design model.

The paper (Table 1) names the symbols but gives no values. The defaults are
the classic cart-pole values (1 kg cart, 0.1 kg pole, 0.5 m), which with the
paper's +-10 N input bound make the model the textbook cart-pole when the
tissue force equals ``m g`` (see ``docs/physics.md``, "Sanity anchor").
"""

from __future__ import annotations

from dataclasses import dataclass

from vaisdc_mj.model.errors import check_positive

__all__ = ["ModelParams", "U_MAX"]

#: The paper's bound on the base force, ``|u| <= U_MAX`` (N): the one place the design
#: bound lives (controllers' defaults, metrics' saturation). A MuJoCo plant's actuator
#: range is its own, read from the MJCF (``motor`` gear and ctrlrange).
U_MAX: float = 10.0


@dataclass(frozen=True)
class ModelParams:
    """Masses and length of the simplified bending model (paper Table 1).

    Attributes:
        M: Mass of the tool base / flexible portion that the actuator drives (kg).
        m: Mass of the tissue under load, a point mass at the tip (kg).
        l: Length of the flexible portion, base to tip (m).
    """

    M: float = 1.0
    m: float = 0.1
    l: float = 0.5

    def __post_init__(self) -> None:
        for name in ("M", "m", "l"):
            object.__setattr__(self, name, check_positive(f"model.{name}", getattr(self, name)))

    @property
    def theta_gain(self) -> float:
        """Coefficient ``(M + m) / (M m l)``: ``thdd = theta_gain * f * theta`` linearised."""
        return (self.M + self.m) / (self.M * self.m * self.l)

    @property
    def input_gain(self) -> float:
        """Coefficient ``1 / (M l)``: ``thdd = -input_gain * F`` linearised."""
        return 1.0 / (self.M * self.l)
