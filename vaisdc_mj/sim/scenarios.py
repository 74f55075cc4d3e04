"""Disturbance scenarios: the tissue force ``f(t)``, initial state, duration, period.

The paper's two disturbances (section 3.1) are the linear force
``d(t) = a t + b`` and a discrete "runout" force that jumps between levels
(its Fig. 4). The paper gives no coefficients; the presets below are ours and
documented in the README. Constant, sinusoidal and impulse-train forces are
added for wider tests. Every profile is a frozen, validated dataclass with a
``kind`` tag so that a scenario round-trips through JSON and TOML.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numba
import numpy as np

from vaisdc_mj.model.configtools import from_mapping, replace_checked
from vaisdc_mj.model.errors import ConfigError, check_choice, check_finite, check_positive
from vaisdc_mj.sim.presets import SCENARIOS, register_scenario
from vaisdc_mj.sim.sensors import sensor_models

__all__ = [
    "ForceProfile",
    "ForceBatch",
    "ConstantForce",
    "LinearForce",
    "RunoutForce",
    "SinusoidalForce",
    "ImpulseTrainForce",
    "ScaledForce",
    "Scenario",
    "MAX_PERIODS",
    "control_periods",
    "SCENARIOS",
    "register_scenario",
    "get_scenario",
    "scenario_from_mapping",
    "FORCE_KINDS",
    "RespirationForce",
]


class ForceProfile:
    """Base of the force profiles: ``f(t)`` in N, and its discontinuities.

    A profile that also moves the tissue (``moves_tissue``: respiration) gives the
    tissue's displacement towards the tool beside ``f``; only a displacement-driven rung
    (the elastic one) expresses it. The MuJoCo rungs driven by force refuse it; the paper
    plant runs it as its ``f`` (the paper's exogenous force: the gap's reference).
    """

    kind: ClassVar[str] = ""
    moves_tissue: ClassVar[bool] = False

    def displacement(self, t: np.ndarray) -> np.ndarray:
        """The tissue's displacement towards the tool (m) at each time of ``t``: none."""
        return np.zeros(np.shape(t))

    def __call__(self, t: float) -> float:
        """Return the force at time ``t`` (s)."""
        raise NotImplementedError

    def values(self, t: np.ndarray) -> np.ndarray:
        """Return the force at each time of ``t``."""
        return np.array([self(float(s)) for s in np.ravel(t)]).reshape(np.shape(t))

    def breakpoints(self, t0: float, t1: float) -> list[float]:
        """Return the times in the open interval ``(t0, t1)`` where ``f`` jumps."""
        return []

    def preview(self, t: float, dt: float, steps: int) -> np.ndarray | None:
        """The forces at ``t, t + dt, ...``, ``steps`` of them; None for no steps.

        What a controller that asks for a preview sees (`controllers.base.Observation`'s
        ``f_preview``): the closed loop, the suite's policy and the timing replay.
        """
        return self.values(t + dt * np.arange(steps)) if steps else None


@dataclass(frozen=True)
class ConstantForce(ForceProfile):
    """A constant force ``f(t) = value``.

    Attributes:
        value: The force (N).
    """

    kind: ClassVar[str] = "constant"
    value: float = 2.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "value", check_finite("force.value", self.value))

    def __call__(self, t: float) -> float:
        """Return the constant force."""
        return self.value

    def values(self, t: np.ndarray) -> np.ndarray:
        """Return the force at each time of ``t``."""
        return np.full(np.shape(t), self.value)


@dataclass(frozen=True)
class LinearForce(ForceProfile):
    """The paper's linearly varying force ``f(t) = a t + b`` (section 3.1, scenario 1).

    Attributes:
        a: Slope (N/s).
        b: Value at ``t = 0`` (N).
    """

    kind: ClassVar[str] = "linear"
    a: float = 0.4
    b: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "a", check_finite("force.a", self.a))
        object.__setattr__(self, "b", check_finite("force.b", self.b))

    def __call__(self, t: float) -> float:
        """Return ``a t + b``."""
        return self.a * t + self.b

    def values(self, t: np.ndarray) -> np.ndarray:
        """Return ``a t + b`` for each time of ``t``."""
        return self.a * np.asarray(t, dtype=float) + self.b


@dataclass(frozen=True)
class RunoutForce(ForceProfile):
    """The paper's discrete "runout" force: constant levels switching at given times.

    ``f(t) = levels[i]`` for ``times[i] <= t < times[i + 1]``; ``times[0]`` must be 0.
    Use `RunoutForce.from_seed` to draw levels and dwell times from a seed.

    Attributes:
        times: Switching times (s), strictly increasing, starting at 0.
        levels: Force level after each switching time (N).
    """

    kind: ClassVar[str] = "runout"
    times: tuple[float, ...] = (0.0, 2.0, 4.0, 6.0, 8.0)
    levels: tuple[float, ...] = (1.0, 3.0, 1.5, 4.0, 2.0)

    def __post_init__(self) -> None:
        times = tuple(check_finite(f"force.times[{i}]", v) for i, v in enumerate(self.times))
        levels = tuple(check_finite(f"force.levels[{i}]", v) for i, v in enumerate(self.levels))
        if not times or len(times) != len(levels):
            raise ConfigError(
                f"force.times has {len(times)} entries and force.levels {len(levels)}; "
                "expected the same number, at least one"
            )
        if times[0] != 0.0:
            raise ConfigError(f"force.times[0]={times[0]!r}; expected 0.0")
        for i in range(1, len(times)):
            if times[i] <= times[i - 1]:
                raise ConfigError(f"force.times[{i}]={times[i]!r}; expected strictly increasing")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "levels", levels)

    @classmethod
    def from_seed(
        cls,
        seed: int,
        duration: float,
        level_range: tuple[float, float] = (0.5, 5.0),
        dwell_range: tuple[float, float] = (1.0, 2.5),
    ) -> RunoutForce:
        """Draw levels uniformly in ``level_range`` with dwell times in ``dwell_range``."""
        lo, hi = level_range
        dlo, dhi = dwell_range
        if not (lo <= hi and 0 < dlo <= dhi):
            raise ConfigError(
                f"runout ranges level={level_range!r}, dwell={dwell_range!r}; "
                "expected lo <= hi and 0 < dwell lo <= dwell hi"
            )
        rng = np.random.default_rng(seed)
        times, levels = [0.0], [float(rng.uniform(lo, hi))]
        t = 0.0
        while True:
            t += float(rng.uniform(dlo, dhi))
            if t >= duration:
                break
            times.append(round(t, 6))
            levels.append(float(rng.uniform(lo, hi)))
        return cls(times=tuple(times), levels=tuple(levels))

    def __call__(self, t: float) -> float:
        """Return the level in force at time ``t``."""
        i = bisect.bisect_right(self.times, t) - 1
        return self.levels[max(i, 0)]

    def values(self, t: np.ndarray) -> np.ndarray:
        """Return the level at each time of ``t``."""
        idx = np.searchsorted(np.asarray(self.times), np.asarray(t, dtype=float), side="right") - 1
        return np.asarray(self.levels)[np.clip(idx, 0, None)]

    def breakpoints(self, t0: float, t1: float) -> list[float]:
        """Return the switching times inside ``(t0, t1)``."""
        return [s for s in self.times[1:] if t0 < s < t1]


@dataclass(frozen=True)
class SinusoidalForce(ForceProfile):
    """A sinusoidal force ``mean + amplitude sin(2 pi freq t + phase)``.

    Attributes:
        mean: Mean force (N).
        amplitude: Amplitude (N), >= 0.
        frequency: Frequency (Hz), > 0.
        phase: Phase (rad).
    """

    kind: ClassVar[str] = "sinusoidal"
    mean: float = 2.5
    amplitude: float = 1.5
    frequency: float = 0.5
    phase: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "mean", check_finite("force.mean", self.mean))
        object.__setattr__(
            self, "amplitude", check_positive("force.amplitude", self.amplitude, allow_zero=True)
        )
        object.__setattr__(self, "frequency", check_positive("force.frequency", self.frequency))
        object.__setattr__(self, "phase", check_finite("force.phase", self.phase))

    def __call__(self, t: float) -> float:
        """Return the force at time ``t``."""
        return self.mean + self.amplitude * math.sin(2 * math.pi * self.frequency * t + self.phase)

    def values(self, t: np.ndarray) -> np.ndarray:
        """Return the force at each time of ``t``."""
        w = 2 * np.pi * self.frequency
        return self.mean + self.amplitude * np.sin(w * np.asarray(t, dtype=float) + self.phase)


@dataclass(frozen=True)
class RespirationForce(ForceProfile):
    """The tissue moving with breathing against a preloaded tool.

    ``f(t) = value`` is the preload, what the straight tool at rest feels with the tissue
    at its mean position; the tissue itself moves towards the tool by ``amplitude sin(2 pi
    rate t)``. The defaults: liver motion of 2.3 mm peak to peak in the anterior-posterior
    direction, 5.3 mm cranial-caudal, under abdominal compression (99 patients, 4D-CT:
    Radiation Oncology 11:150, 2016), taken along an anterior tool's axis; 15 breaths a
    minute, the middle of a resting adult's 12-20.

    Attributes:
        value: The preload (N).
        amplitude: The tissue's displacement amplitude (m), >= 0.
        rate: Breaths per second (Hz), > 0.
    """

    kind: ClassVar[str] = "respiration"
    moves_tissue: ClassVar[bool] = True
    value: float = 2.0
    amplitude: float = 1.15e-3
    rate: float = 0.25

    def __post_init__(self) -> None:
        object.__setattr__(self, "value", check_finite("force.value", self.value))
        object.__setattr__(
            self, "amplitude", check_positive("force.amplitude", self.amplitude, allow_zero=True)
        )
        object.__setattr__(self, "rate", check_positive("force.rate", self.rate))

    def __call__(self, t: float) -> float:
        """Return the preload."""
        return self.value

    def values(self, t: np.ndarray) -> np.ndarray:
        """Return the preload at each time of ``t``."""
        return np.full(np.shape(t), self.value)

    def displacement(self, t: np.ndarray) -> np.ndarray:
        """The tissue's displacement towards the tool (m) at each time of ``t``."""
        return self.amplitude * np.sin(2.0 * np.pi * self.rate * np.asarray(t, dtype=float))


@dataclass(frozen=True)
class ImpulseTrainForce(ForceProfile):
    """A base force plus rectangular pulses of ``amplitude`` and ``width`` every ``period``.

    Attributes:
        base: Force between pulses (N).
        amplitude: Height of each pulse above the base (N).
        period: Time between pulse starts (s), > width.
        width: Pulse duration (s), > 0.
        start: Start of the first pulse (s), >= 0.
    """

    kind: ClassVar[str] = "impulse"
    base: float = 1.5
    amplitude: float = 3.0
    period: float = 2.0
    width: float = 0.1
    start: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "base", check_finite("force.base", self.base))
        object.__setattr__(self, "amplitude", check_finite("force.amplitude", self.amplitude))
        object.__setattr__(self, "period", check_positive("force.period", self.period))
        object.__setattr__(self, "width", check_positive("force.width", self.width))
        object.__setattr__(
            self, "start", check_positive("force.start", self.start, allow_zero=True)
        )
        if self.width >= self.period:
            raise ConfigError(
                f"force.width={self.width!r} is not below force.period={self.period!r}"
            )

    def __call__(self, t: float) -> float:
        """Return the force at time ``t``."""
        if t < self.start:
            return self.base
        phase = (t - self.start) % self.period
        return self.base + (self.amplitude if phase < self.width else 0.0)

    def breakpoints(self, t0: float, t1: float) -> list[float]:
        """Return the pulse edges inside ``(t0, t1)``."""
        out = []
        k = max(0, math.floor((t0 - self.start) / self.period))
        while True:
            s = self.start + k * self.period
            if s >= t1:
                break
            for edge in (s, s + self.width):
                if t0 < edge < t1:
                    out.append(edge)
            k += 1
        return out


@dataclass(frozen=True)
class ScaledForce(ForceProfile):
    """Another profile times a factor: a randomised episode's force levels.

    Attributes:
        profile: The profile scaled.
        scale: The factor, > 0.
    """

    kind: ClassVar[str] = "scaled"
    profile: ForceProfile = field(default_factory=lambda: ConstantForce())
    scale: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "scale", check_positive("force.scale", self.scale))

    def __call__(self, t: float) -> float:
        """Return ``scale * profile(t)``."""
        return self.scale * self.profile(t)

    def values(self, t: np.ndarray) -> np.ndarray:
        """Return ``scale * profile(t)`` for each time of ``t``."""
        return self.scale * self.profile.values(t)

    def breakpoints(self, t0: float, t1: float) -> list[float]:
        """The profile's jumps."""
        return self.profile.breakpoints(t0, t1)


def _force_dict(force: ForceProfile) -> dict[str, Any]:
    # The profile's fields as they are (floats and tuples of floats): asdict's deep
    # copy of a long runout profile cost more than the rest of an episode's record.
    fields = {f.name: getattr(force, f.name) for f in dataclasses.fields(force)}
    fields = {k: _force_dict(v) if isinstance(v, ForceProfile) else v for k, v in fields.items()}
    return {"kind": force.kind, **fields}


class ForceBatch:
    """Many force profiles evaluated at once: ``f_i(t)`` for rows of episodes.

    Each row equals its profile's scalar calls bit for bit (tested): profiles of a
    kind with an exact array form (constant, linear: the same IEEE operations;
    runout: a table lookup) are evaluated together, the others one call at a time.

    Args:
        profiles: One profile per episode.

    Example:
        >>> fb = ForceBatch([ConstantForce(2.0), LinearForce(a=1.0, b=0.5)])
        >>> fb(np.array([0, 1]), np.array([[0.0, 1.0], [0.0, 1.0]])).tolist()
        [[2.0, 2.0], [0.5, 1.5]]
    """

    def __init__(self, profiles: Sequence[ForceProfile]) -> None:
        self.profiles = list(profiles)
        n = len(self.profiles)
        self._kind = np.full(n, -1)  # index into self._forms, -1: scalar calls
        self._forms: list[Callable[[np.ndarray, np.ndarray], np.ndarray]] = []
        members: dict[type, list[int]] = {}
        for i, p in enumerate(self.profiles):
            if type(p) in (ConstantForce, LinearForce, RunoutForce):
                members.setdefault(type(p), []).append(i)
        for cls, ids in members.items():
            self._kind[ids] = len(self._forms)
            self._forms.append(_array_form(cls, [self.profiles[i] for i in ids], ids, n))
        whole = len(self._forms) == 1 and bool((self._kind == 0).all())
        self._whole = self._forms[0] if whole else None
        #: Whether any profile moves the tissue (`ForceProfile.moves_tissue`).
        self.moving = any(p.moves_tissue for p in self.profiles)

    def displacement(self, ids: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The tissue's displacements ``d[j, k]`` (m) of profiles ``ids[j]`` at ``t[j, k]``."""
        t = np.asarray(t, dtype=float)
        out = np.zeros(t.shape)
        if self.moving:
            for j, i in enumerate(np.asarray(ids).tolist()):
                p = self.profiles[int(i)]
                if p.moves_tissue:
                    out[j] = p.displacement(t[j])
        return out

    def __call__(self, ids: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Forces ``f[j, k] = profiles[ids[j]](t[j, k])``; ``t`` has one row per id."""
        t = np.asarray(t, dtype=float)
        if self._whole is not None:  # every profile of one array form (read-only result)
            return self._whole(ids, t)
        out = np.empty(t.shape)
        kind = self._kind[ids]
        for g, form in enumerate(self._forms):
            sel = np.flatnonzero(kind == g)
            if sel.size:
                out[sel] = form(ids[sel], t[sel])
        for j in np.flatnonzero(kind < 0).tolist():
            p = self.profiles[int(ids[j])]
            out[j] = [float(p(float(tk))) for tk in t[j].tolist()]
        return out


def _array_form(
    cls: type, profiles: list[ForceProfile], ids: list[int], n: int
) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    # The exact array form of one kind; its tables are indexed by episode (n rows).
    def table(rows: list[tuple[float, ...]], fill: float) -> np.ndarray:
        width = max(len(r) for r in rows)
        out = np.full((n, width), fill)
        for i, r in zip(ids, rows, strict=True):
            out[i, : len(r)] = r
        return out

    if cls is ConstantForce:
        value = table([(p.value,) for p in profiles], 0.0)[:, 0]
        return lambda rows, t: np.broadcast_to(value[rows][:, None], t.shape)
    if cls is LinearForce:
        a = table([(p.a,) for p in profiles], 0.0)[:, 0]
        b = table([(p.b,) for p in profiles], 0.0)[:, 0]
        return lambda rows, t: a[rows][:, None] * t + b[rows][:, None]  # a t + b, as __call__
    # Runout: the level after the last switching time <= t (bisect_right), as __call__.
    times = table([p.times for p in profiles], math.inf)
    levels = table([p.levels for p in profiles], math.nan)
    counts = np.zeros(n, dtype=np.int64)
    counts[ids] = [len(p.times) for p in profiles]

    def runout(rows: np.ndarray, t: np.ndarray) -> np.ndarray:
        out = np.empty(t.shape)
        _runout_levels(times, levels, counts, np.asarray(rows, dtype=np.int64), t, out)
        return out

    return runout


@numba.njit(cache=True)
def _runout_levels(
    times: np.ndarray,
    levels: np.ndarray,
    counts: np.ndarray,
    rows: np.ndarray,
    t: np.ndarray,
    out: np.ndarray,
) -> None:
    # bisect_right on each row's switching times (a profile can have hundreds).
    for j in range(rows.shape[0]):
        r = rows[j]
        for k in range(t.shape[1]):
            lo, hi = 0, counts[r]
            while lo < hi:
                mid = (lo + hi) // 2
                if t[j, k] < times[r, mid]:
                    hi = mid
                else:
                    lo = mid + 1
            out[j, k] = levels[r, max(lo - 1, 0)]


FORCE_KINDS: dict[str, type[ForceProfile]] = {
    c.kind: c
    for c in (
        ConstantForce,
        LinearForce,
        RunoutForce,
        SinusoidalForce,
        ImpulseTrainForce,
        RespirationForce,
    )
}

#: The most control periods a scenario may have (20 000 s at the presets' 20 ms).
MAX_PERIODS = 10**6


def control_periods(
    duration: float, dt: float, what: str = "scenario.duration", per: str = "scenario.dt"
) -> int:
    """The whole number of control periods ``dt`` in ``duration`` (1 to `MAX_PERIODS`).

    Anything else is a one-line `ConfigError` naming ``what`` and ``per``.

    Example:
        >>> control_periods(2.0, 0.02)
        100
    """
    n = round(duration / dt)
    if n > MAX_PERIODS:  # (a typo in dt, not a run: 1e-9 s would allocate 75 GiB)
        raise ConfigError(
            f"{what}={duration!r} over {per}={dt!r} is {n:.3g} control periods; at most "
            f"{MAX_PERIODS:.0e}"
        )
    if n < 1 or abs(n * dt - duration) > 1e-9 * max(1.0, duration):
        raise ConfigError(f"{what}={duration!r} is not an integer multiple of {per}={dt!r}")
    return n


@dataclass(frozen=True)
class Scenario:
    """Everything that defines one closed-loop experiment apart from plant and controller.

    Attributes:
        name: A label for reports.
        force: The tissue force profile ``f(t)``.
        initial_state: ``[x, theta, xdot, thetadot]`` at ``t = 0`` (m, rad, m/s, rad/s).
        duration: Length of the run (s); an integer multiple of ``dt``.
        dt: Control period (s); the controller runs and the input is held once per period.
        seed: Seed of the random draws (a seeded runout profile, sensor noise); None: 0
            for the noise.
        theta_fail: ``|theta|`` (rad) counted as collapse of the tool.
        sensor_noise: Standard deviation of Gaussian noise on each measured state
            component ``[x, theta, xdot, thetadot]`` (m, rad, m/s, rad/s).
        force_noise: Standard deviation of Gaussian noise on the measured force (N).
        input_delay: Control periods between a command and its application (>= 0).
        sensors: A sensor model per channel (`vaisdc_mj.sim.sensors`): ``{channel:
            {std, bias, quantum, delay, rate_hz}}`` on top of the noise above; stored
            as ``((channel, SensorModel), ...)``. Empty: every channel reads as observed.
    """

    name: str = "linear"
    force: ForceProfile = field(default_factory=LinearForce)
    initial_state: tuple[float, float, float, float] = (0.0, 0.2, 0.0, 0.0)
    duration: float = 10.0
    dt: float = 0.02
    seed: int | None = None
    theta_fail: float = math.pi / 2
    sensor_noise: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    force_noise: float = 0.0
    input_delay: int = 0
    sensors: Any = ()

    def __post_init__(self) -> None:
        if not isinstance(self.force, ForceProfile):
            raise ConfigError(f"scenario.force={self.force!r} is not a force profile")
        z0 = tuple(self.initial_state)
        if len(z0) != 4:
            raise ConfigError(
                f"scenario.initial_state has {len(z0)} entries; "
                "expected 4 (x, theta, xdot, thetadot)"
            )
        z0 = tuple(check_finite(f"scenario.initial_state[{i}]", v) for i, v in enumerate(z0))
        object.__setattr__(self, "initial_state", z0)
        dt = check_positive("scenario.dt", self.dt)
        duration = check_positive("scenario.duration", self.duration)
        n = control_periods(duration, dt)
        object.__setattr__(self, "dt", dt)
        object.__setattr__(self, "duration", duration)
        noise = tuple(self.sensor_noise)
        if len(noise) != 4:
            raise ConfigError(f"scenario.sensor_noise has {len(noise)} entries; expected 4")
        noise = tuple(
            check_positive(f"scenario.sensor_noise[{i}]", v, allow_zero=True)
            for i, v in enumerate(noise)
        )
        object.__setattr__(self, "sensor_noise", noise)
        object.__setattr__(
            self,
            "force_noise",
            check_positive("scenario.force_noise", self.force_noise, allow_zero=True),
        )
        d = self.input_delay
        if isinstance(d, bool) or not isinstance(d, int) or not 0 <= d <= n:
            raise ConfigError(
                f"scenario.input_delay={d!r}; expected an integer from 0 to the run's {n} "
                "control periods"
            )
        object.__setattr__(self, "sensors", sensor_models(self.sensors, dt))
        for channel, model in self.sensors:  # a delay past the run's end reads nothing
            if model.delay > n:
                raise ConfigError(
                    f"scenario.sensors.{channel}.delay={model.delay!r}; expected at most the "
                    f"run's {n} control periods"
                )
        fail = check_positive("scenario.theta_fail", self.theta_fail)
        object.__setattr__(self, "theta_fail", fail)
        if abs(z0[1]) >= fail:
            raise ConfigError(
                f"scenario.initial_state theta={z0[1]!r} is beyond theta_fail={fail!r}"
            )

    @property
    def n_steps(self) -> int:
        """Number of control periods in the run."""
        return round(self.duration / self.dt)

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready description of the scenario."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["force"] = _force_dict(self.force)
        out["initial_state"] = list(self.initial_state)
        out["sensor_noise"] = list(self.sensor_noise)
        if self.sensors:  # (left out when empty: descriptions and run hashes as before)
            out["sensors"] = {n: dataclasses.asdict(m) for n, m in self.sensors}
        else:
            del out["sensors"]
        return out


def linear_preset() -> Scenario:
    """The paper's linearly varying force ``f = a t + b`` (the ``linear`` preset)."""
    return Scenario(name="linear", force=LinearForce())


def runout_preset() -> Scenario:
    """The paper's discrete runout force (the ``runout`` preset)."""
    return Scenario(name="runout", force=RunoutForce())


def constant_preset() -> Scenario:
    """A constant force (the ``constant`` preset)."""
    return Scenario(name="constant", force=ConstantForce())


def sinusoidal_preset() -> Scenario:
    """A sinusoidal force (the ``sinusoidal`` preset)."""
    return Scenario(name="sinusoidal", force=SinusoidalForce())


def impulse_preset() -> Scenario:
    """A train of force pulses (the ``impulse`` preset)."""
    return Scenario(name="impulse", force=ImpulseTrainForce())


def respiration_preset() -> Scenario:
    """The tissue moving with breathing (the ``respiration`` preset; elastic rung only).

    A 2 N preload and the tool a little bent (0.02 rad), so that it touches the
    displacement-driven tissue from the start; 20 s, five breaths.
    """
    return Scenario(
        name="respiration",
        force=RespirationForce(),
        initial_state=(0.0, 0.02, 0.0, 0.0),
        duration=20.0,
    )


def get_scenario(name: str, seed: int | None = None) -> Scenario:
    """Return the named preset; with ``seed``, a runout preset draws its levels from it."""
    check_choice("scenario", name, SCENARIOS)
    sc = SCENARIOS[name]()
    if not isinstance(sc, Scenario):
        raise ConfigError(
            f"scenario {name!r}: its factory returned a {type(sc).__name__}; expected a Scenario"
        )
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ConfigError(f"seed={seed!r} is invalid; expected an integer >= 0")
        force = sc.force
        if isinstance(force, RunoutForce):
            force = RunoutForce.from_seed(seed, sc.duration)
        sc = dataclasses.replace(sc, force=force, seed=seed)
    return sc


def scenario_from_mapping(data: Mapping[str, Any], seed: int | None = None) -> Scenario:
    """Build a scenario from a TOML ``[scenario]`` table.

    ``preset`` (default ``"linear"``) names the starting point; ``[scenario.force]`` may
    set ``kind`` and that profile's fields; the other keys are `Scenario` fields.
    """
    data = dict(data)
    preset = data.pop("preset", "linear")
    if not isinstance(preset, str):
        raise ConfigError(f"scenario.preset={preset!r} has the wrong type; expected a string")
    base = get_scenario(preset, seed=seed)
    force_data = data.pop("force", None)
    if "seed" in data:
        raise ConfigError("scenario.seed is set with --seed, not in the config file")
    force = base.force
    if force_data is not None:
        if not isinstance(force_data, Mapping):
            raise ConfigError(f"scenario.force={force_data!r} must be a table")
        force_data = dict(force_data)
        kind = force_data.pop("kind", force.kind)
        check_choice("force kind", kind, FORCE_KINDS)
        cls = FORCE_KINDS[kind]
        if kind == force.kind:
            force = replace_checked(force, "scenario.force", **force_data)
        else:
            force = from_mapping(cls, force_data, "scenario.force")
    sc = replace_checked(dataclasses.replace(base, force=force), "scenario", **data)
    return sc
