"""The controller interface: ``reset()`` and a call with the observation.

A controller knows only the design model (``vaisdc_mj`` model modules), never
the plant it runs on.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field

import numpy as np

from vaisdc_mj.model.errors import ConfigError, NumericalError, all_finite, check_finite

__all__ = ["Observation", "ControlInfo", "Controller", "BatchLaw", "BatchReport", "check_bounds"]


@dataclass(frozen=True)
class Observation:
    """What a controller sees at a control sample.

    Attributes:
        t: Time (s).
        z: Design state ``[x, theta, xdot, thetadot]``.
        f_measured: The measured tissue force (N).
        f_preview: Forces at ``t, t + dt, ...`` for controllers that ask for a preview
            (``preview_steps > 0``); None otherwise.
        x: The plant's full state (the coordinates of a full-state design model), for
            controllers with ``full_state`` (the oracle), noise-free; None otherwise or
            when the plant offers none.
        y: What the sensor channels read (``vaisdc_mj.sim.sensors.CHANNELS`` order:
            encoder, chord, base-moment, touch, curvature-1 to -3), for controllers with
            ``sensors``; None otherwise.
        y_fresh: Which channels took a new sample at this instant (the others hold
            their last one); None with ``y``.
    """

    t: float
    z: np.ndarray
    f_measured: float
    f_preview: np.ndarray | None = None
    x: np.ndarray | None = None
    y: np.ndarray | None = None
    y_fresh: np.ndarray | None = None


@dataclass
class ControlInfo:
    """What a controller reports about one call.

    Attributes:
        solve_time: Time spent in the optimiser (s); 0 for explicit laws.
        iterations: Optimiser iterations (0 for explicit laws).
        status: Optimiser status (``"solved"``), or ``"explicit"`` for explicit laws.
        fallback: ``""`` when the optimiser's answer was used, else which fallback
            produced the input (``"shifted"``: the previous plan, ``"lqr"``).
        plan: The optimal input sequence over the control horizon, when there is one.
    """

    solve_time: float = 0.0
    iterations: int = 0
    status: str = "explicit"
    fallback: str = ""
    plan: np.ndarray | None = field(default=None, repr=False)


def check_bounds(u_min: float, u_max: float, where: str) -> None:
    """Raise `ConfigError` unless ``u_min < u_max`` (infinite bounds allowed)."""
    for name, v in (("u_min", u_min), ("u_max", u_max)):
        if isinstance(v, bool) or not isinstance(v, int | float) or math.isnan(v):
            raise ConfigError(f"{where}.{name}={v!r} is not a number")
    if not u_min < u_max:
        raise ConfigError(
            f"{where}.u_min={u_min!r} is not below {where}.u_max={u_max!r}; expected u_min < u_max"
        )


def check_state(z: np.ndarray, t: float) -> np.ndarray:
    """Return ``z`` as a float array of 4, or raise on a wrong shape or a NaN."""
    z = np.asarray(z, dtype=float)
    if z.shape != (4,):
        raise ConfigError(f"state has shape {z.shape}; expected (4,) [x, theta, xdot, thetadot]")
    if not all_finite(z):
        raise NumericalError(f"state {z.tolist()} at t={t:.6g} is not finite")
    return z


class Controller(abc.ABC):
    """Base class: a feedback law from observations to the base force ``u`` (N)."""

    #: Registry name of the variant, set by the factory.
    name: str = ""
    #: Number of future force samples the controller wants in ``Observation.f_preview``.
    preview_steps: int = 0
    #: Whether the controller reads the plant's full state (``Observation.x``).
    full_state: bool = False
    #: The sensor channels the controller reads (``Observation.y``); () for none.
    sensors: tuple[str, ...] = ()

    @abc.abstractmethod
    def reset(self) -> None:
        """Forget all internal state before a new run."""

    @abc.abstractmethod
    def __call__(self, obs: Observation) -> tuple[float, ControlInfo]:
        """Return the input ``u`` for ``obs`` and an info record."""

    def batch_key(self) -> Hashable | None:
        """A key shared by controllers whose laws one `BatchLaw` evaluates together.

        The closed loop groups a batch's controllers by it and calls their
        `batch_law` once per period for the whole group. None (the default): the
        controller is called one episode at a time.
        """
        return None

    def batch_law(self, group: Sequence[Controller]) -> BatchLaw:
        """The law of ``group`` (controllers with this one's `batch_key`, this one among them).

        Called once per run of the closed loop, after every controller's reset: the
        law takes over the controllers' state for that run.
        """
        raise NotImplementedError(f"{type(self).__name__} has no batch law")

    @staticmethod
    def _finite_force(obs: Observation) -> float:
        # A NaN or infinite reading is numerical trouble (it ends the episode); a value
        # that is not a number at all is a caller's error.
        f = obs.f_measured
        if isinstance(f, float | int | np.floating | np.integer) and not math.isfinite(f):
            raise NumericalError(f"measured force {float(f)!r} at t={obs.t:.6g} is not finite")
        return check_finite("observation.f_measured", f)


@dataclass
class BatchReport:
    """What an optimising `BatchLaw` reports about its last call, row by row.

    The fields of `ControlInfo`, one entry per row of the call.
    """

    solve_time: np.ndarray
    iterations: np.ndarray
    status: list[str]
    fallback: list[str]
    plans: list[np.ndarray | None]


class BatchLaw(abc.ABC):
    """One feedback law evaluated for a group of episodes at once (`Controller.batch_law`).

    Its contract: row ``j``'s input equals what the group's controller ``rows[j]``
    would return for the same observation, bit for bit, with the controller's state
    advanced the same way; an optimising law's `report` gives each row the
    `ControlInfo` the call would (its wall-clock times aside). The closed loop hands
    it only finite states (and finite forces when ``uses_force``); for any other row
    it calls the controller itself, whose error then ends the episode.
    """

    #: Whether the law reads the measured force (then a non-finite one is an error).
    uses_force: bool = True

    @abc.abstractmethod
    def __call__(self, rows: np.ndarray, z: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Inputs ``u`` for group members ``rows`` with states ``z`` and forces ``f``.

        Shapes: ``rows`` and ``f`` (m,), ``z`` (m, 4); returns (m,).
        """

    def report(self) -> BatchReport | None:
        """The rows' reports of the last call; None for an explicit law (the default)."""
        return None
