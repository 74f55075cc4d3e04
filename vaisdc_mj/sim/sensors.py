"""What the instrument's sensors read: named channels, each through its own sensor model.

The channels (`CHANNELS`) and where each comes from:

- ``encoder``: the base position ``x`` (m), the slider's ``jointpos`` in the MJCF;
- ``chord``: the chord angle ``theta`` (rad), the curvature integrated along the tool
  (what fibre Bragg gratings give), computed from the hinge angles;
- ``base-moment``: the tool's bending moment at its base (N m), a strain gauge there:
  the MJCF ``torque`` sensor at the base hinge (0 on the paper plant, a pinned link);
- ``touch``: the tip's contact force (N), the MJCF ``touch`` sensor: the force every
  controller's schedule reads (``f_measured``);
- ``curvature-1`` ... ``curvature-3``: fibre Bragg gratings, each the mean curvature
  (1/m) over its third of the tool, base first: the MJCF's ``tendonpos`` sensors on
  fixed tendons that sum the hinge angles of each gauge (0 on the paper plant, a rigid
  link; NaN where a chain has no hinge in a gauge).

``encoder`` and ``chord`` read the observation's ``x`` and ``theta``, with the
scenario's ``sensor_noise`` (the noise full-state controllers see too), and ``touch``
the measured force with the scenario's ``force_noise``. On top of that, a scenario's
``sensors`` table gives any channel a `SensorModel`: white noise, a bias, a
quantisation step, a delay in control periods and a sample rate (held between
samples). With no table the readings are the observation's, as before sensors had
models.

Example:
    >>> bank = SensorBank({"encoder": SensorModel(quantum=1e-3)}, dt=0.02, seed=0)
    >>> y, fresh = bank.read(np.array([0.0123, 0.1, 0.0, 2.0]))
    >>> float(y[0]), bool(fresh.all())
    (0.012, True)
"""

from __future__ import annotations

import collections
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from vaisdc_mj.model.errors import ConfigError

__all__ = [
    "CHANNELS",
    "CURVATURE",
    "CURVATURE_STATIONS",
    "UNITS",
    "SensorModel",
    "SensorBank",
    "sensor_models",
]

#: Curvature stations along the tool (the MJCF's ``curvature_stations``, at most).
CURVATURE_STATIONS = 3
#: The curvature stations' channels, base first.
CURVATURE: tuple[str, ...] = tuple(f"curvature-{j}" for j in range(1, CURVATURE_STATIONS + 1))
#: The sensor channels, in the order of a reading ``y``.
CHANNELS: tuple[str, ...] = ("encoder", "chord", "base-moment", "touch", *CURVATURE)
#: Each channel's unit.
UNITS: dict[str, str] = {
    "encoder": "m",
    "chord": "rad",
    "base-moment": "N m",
    "touch": "N",
    **dict.fromkeys(CURVATURE, "1/m"),
}


@dataclass(frozen=True)
class SensorModel:
    """How one channel reads its signal.

    The reading at a sample is ``q(s(t - delay dt) + bias + std n)``: the signal
    ``delay`` control periods ago, sampled at ``rate_hz`` and held between samples
    (noise drawn once per sample), rounded to the quantisation step ``quantum``.

    Attributes:
        std: White-noise standard deviation (the channel's unit), >= 0.
        bias: Constant offset (the channel's unit), finite.
        quantum: Quantisation step (the channel's unit), >= 0; 0: none.
        delay: Control periods between the signal and its reading, an integer >= 0.
        rate_hz: Samples per second; None: one per control period. The control rate
            must be an integer multiple of it (checked with the control period).
    """

    std: float = 0.0
    bias: float = 0.0
    quantum: float = 0.0
    delay: int = 0
    rate_hz: float | None = None

    def check(self, name: str) -> SensorModel:
        """Return this model, or raise `ConfigError` naming the bad value of channel ``name``."""

        def number(key: str, v: Any, lo_ok: bool) -> None:
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not math.isfinite(v)
                or (lo_ok is not None and (v < 0 or (v == 0 and not lo_ok)))
            ):
                need = {
                    True: "a finite number >= 0",
                    False: "a finite number > 0",
                    None: "a finite number",
                }[lo_ok]
                raise ConfigError(f"scenario.sensors.{name}.{key}={v!r}; expected {need}")

        number("std", self.std, True)
        number("bias", self.bias, None)
        number("quantum", self.quantum, True)
        d = self.delay
        if isinstance(d, bool) or not isinstance(d, int) or d < 0:
            raise ConfigError(
                f"scenario.sensors.{name}.delay={d!r}; expected an integer >= 0 (control periods)"
            )
        if self.rate_hz is not None:
            number("rate_hz", self.rate_hz, False)
        return self

    def every(self, dt: float, name: str) -> int:
        """Control periods per sample at control period ``dt``; raises if the rates don't divide."""
        if self.rate_hz is None:
            return 1
        k = round(1.0 / (dt * self.rate_hz))
        if k < 1 or abs(k * dt * self.rate_hz - 1.0) > 1e-9:
            raise ConfigError(
                f"scenario.sensors.{name}.rate_hz={self.rate_hz!r}; expected the control rate "
                f"{1.0 / dt:g} Hz divided by an integer (e.g. {1.0 / dt:g}, {0.5 / dt:g}, "
                f"{0.25 / dt:g})"
            )
        return k

    @property
    def identity(self) -> bool:
        """Whether the model reads its signal as it is."""
        return self == SensorModel()


def sensor_models(table: Any, dt: float | None = None) -> tuple[tuple[str, SensorModel], ...]:
    """The ``sensors`` table of a scenario: ``{channel: {setting: value}}``, checked.

    Args:
        table: A mapping from channel names (`CHANNELS`) to `SensorModel` settings
            (a mapping or a `SensorModel`), or the tuple of pairs this returns.
        dt: The control period (s), to check the sample rates against; None: unchecked.

    Returns:
        ``((channel, model), ...)`` in `CHANNELS` order, identity models left out.
    """
    if isinstance(table, tuple):
        table = dict(table)
    if not isinstance(table, Mapping):
        raise ConfigError(
            f"scenario.sensors={table!r}; expected a table {{channel: {{setting: value}}}}"
        )
    allowed = {f.name for f in fields(SensorModel)}
    out = {}
    for name, spec in table.items():
        if name not in CHANNELS:
            raise ConfigError(
                f"scenario.sensors.{name}: unknown channel; allowed: {', '.join(CHANNELS)}"
            )
        if isinstance(spec, SensorModel):
            model = spec
        elif isinstance(spec, Mapping):
            unknown = sorted(set(spec) - allowed)
            if unknown:
                raise ConfigError(
                    f"unknown setting scenario.sensors.{name}.{unknown[0]}; "
                    f"allowed: {', '.join(sorted(allowed))}"
                )
            model = SensorModel(**spec)
        else:
            raise ConfigError(f"scenario.sensors.{name}={spec!r}; expected a table of settings")
        model.check(name)
        if dt is not None:
            model.every(dt, name)
        if not model.identity:
            out[name] = model
    return tuple((n, out[n]) for n in CHANNELS if n in out)


class SensorBank:
    """One episode's channels through their sensor models (`read` once per control period).

    Args:
        models: ``{channel: SensorModel}`` (channels without one read their signal).
        dt: The control period (s).
        seed: The episode's seed (each channel's noise is its own stream, apart from the
            scenario's and the other channels').
    """

    def __init__(self, models: Mapping[str, SensorModel], dt: float, seed: int) -> None:
        self.models = [models.get(n, SensorModel()) for n in CHANNELS]
        self.every = [m.every(dt, n) for m, n in zip(self.models, CHANNELS, strict=True)]
        # One noise stream per channel: a channel's readings do not depend on which other
        # channels have models (with one shared stream, adding the curvature stations'
        # noise had moved the base moment's).
        self.rngs = [np.random.default_rng([seed, 11, i]) for i in range(len(CHANNELS))]
        self.active = [i for i, m in enumerate(self.models) if not m.identity]
        self.k = 0
        self.history: collections.deque[np.ndarray] = collections.deque(
            maxlen=max(m.delay for m in self.models) + 1
        )
        self.held = np.full(len(CHANNELS), np.nan)

    def read(self, signal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The readings of this period and which channels took a new sample.

        Args:
            signal: Each channel's true value now (`CHANNELS` order; as observed).

        Returns:
            ``(y, fresh)``: the readings and a mask of the channels sampled now
            (the others hold their last sample).
        """
        signal = np.asarray(signal, dtype=float)
        self.history.append(signal)
        y = signal.copy()
        fresh = np.ones(len(CHANNELS), dtype=bool)
        for i in self.active:
            m = self.models[i]
            if self.k % self.every[i]:
                fresh[i] = False
                y[i] = self.held[i]
                continue
            # (before `delay` periods have passed, the first reading stands in)
            v = self.history[max(len(self.history) - 1 - m.delay, 0)][i] + m.bias
            if m.std > 0:
                v += m.std * float(self.rngs[i].normal())
            if m.quantum > 0:
                v = m.quantum * math.floor(v / m.quantum + 0.5)
            y[i] = self.held[i] = v
        self.k += 1
        return y, fresh
