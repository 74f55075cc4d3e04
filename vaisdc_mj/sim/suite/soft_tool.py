"""The soft_tool domain: the MuJoCo soft-tool chain as dm_control tasks.

Follows ``dm_control/suite/cartpole.py``: a `Physics` subclass with named
accessors, a `ForceRejection` task, factory functions in a tagged ``SUITE``.
The chain of N segments comes from the same generator as `MujocoPlant`
(``models/soft_tool``). Actions are normalised to the motor's ``ctrlrange``
(``[-1, 1]``; its gear in the MJCF makes the force); the tissue force ``f(t)`` is
applied once per *physics* step, through the same kernel as `MujocoPlant` and a
batch (`chain.ChainRows.advance`, with its time rule: step ``i`` starts at ``i h``),
so all of them see the disturbance at the same instants.
"""

from __future__ import annotations

import collections
import math

import numpy as np
from dm_control import mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_control.utils import containers, rewards
from dm_env import specs

from vaisdc_mj.model.errors import ConfigError, check_choice
from vaisdc_mj.sim.plants.chain import (
    ChainLayout,
    OneChain,
    base_moment,
    chord,
    chord_rows,
    contact_from_xpos,
    curvature,
    design_values,
    in_contact,
    measured_force,
    set_design_state,
    set_tissue_force,
)
from vaisdc_mj.sim.plants.mujoco_model import ChainSettings, build_model
from vaisdc_mj.sim.randomize import check_randomization, draw_parameters, episode_fields
from vaisdc_mj.sim.scenarios import (
    ForceBatch,
    ForceProfile,
    ImpulseTrainForce,
    LinearForce,
    RunoutForce,
    ScaledForce,
)

__all__ = [
    "SUITE",
    "Physics",
    "ForceRejection",
    "linear_force",
    "runout_force",
    "impulse_force",
    "observation",
    "reward",
    "rewards_of",
    "signals",
    "termination",
    "ends",
    "ends_rows",
    "motor_control",
    "motor_controls",
]

#: Episode length (s) when the task factory is given none.
DEFAULT_TIME_LIMIT = 10.0
_CONTROL_TIMESTEP = 0.02
#: Base hinge of the task's tool (`ChainSettings.base`, whose default it shares):
#: "clamped" (the beam's root, 2 EI / h; a self-stable tool below buckling, on which the
#: paper-designed controllers fail: docs/findings.md) or "free" (the paper's assumption:
#: an unsprung base hinge, which they are designed for).
_DEFAULT_BASE = ChainSettings().base
#: Tissue rung of the task (`ChainSettings.tissue`, whose default it shares).
_DEFAULT_TISSUE = ChainSettings().tissue
#: Segments of the task's tool (`ChainSettings.segments`, whose default it shares: None,
#: the MJCF's ``segments`` numeric, 10), as every other command's plant.
_DEFAULT_SEGMENTS = ChainSettings().segments
# Long enough for any episode: a runout profile drawn for this horizon.
_PROFILE_HORIZON = 600.0
FORCE_KINDS = ("linear", "runout", "impulse")

SUITE = containers.TaggedTasks()


def get_model_and_assets(
    segments: int | None = _DEFAULT_SEGMENTS,
    tissue: str = _DEFAULT_TISSUE,
    base: str = _DEFAULT_BASE,
    model: str | None = None,
    chain: dict | None = None,
) -> tuple[str, dict]:
    """The generated scene XML and its assets (the tool XML) for N segments.

    ``chain``: more `ChainSettings` fields (the physical values: bending_stiffness, ...).
    """
    settings = ChainSettings(
        segments=segments, tissue=tissue, base=base, model=model, **dict(chain or {})
    )
    return _scene(settings)


def _scene(settings: ChainSettings) -> tuple[str, dict]:
    # The scene XML and its assets of a checked chain (`get_model_and_assets`, `_make`).
    built = build_model(settings)
    return built.scene_xml, {"soft_tool.xml": built.tool_xml.encode()}


class Physics(mujoco.Physics):
    """Physics of the soft-tool scene with named accessors."""

    _layout_cache: tuple[int, ChainLayout] | None = None
    _rows_cache: tuple[int, int, OneChain] | None = None
    _forces_cache: tuple[ForceProfile, ForceBatch] | None = None
    #: The tissue force profile ``f(t)`` the task applies per physics step (None: none).
    force_profile: ForceProfile | None = None

    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` physics steps with the task's tissue force held per step."""
        profile = self.force_profile
        if profile is None:
            super().step(nstep)
            return
        m, d = self.model.ptr, self.data.ptr
        key = (id(m), id(d))
        if self._rows_cache is None or self._rows_cache[:2] != key:
            self._rows_cache = (*key, OneChain(m, d, self.layout()))
        if self._forces_cache is None or self._forces_cache[0] is not profile:
            self._forces_cache = (profile, ForceBatch([profile]))
        with self.check_invalid_state():
            # Ends with mj_forward: sensors and contacts of the new state.
            self._rows_cache[2].advance(None, self._forces_cache[1], nstep)

    def layout(self) -> ChainLayout:
        """The chain's indices and geometry (read once per compiled model)."""
        key = id(self.model.ptr)
        if self._layout_cache is None or self._layout_cache[0] != key:
            self._layout_cache = (key, ChainLayout.from_model(self.model.ptr))
        return self._layout_cache[1]

    def after_reset(self) -> None:
        """Forward with actuation on: the tissue press is set by the task, and is meaningful."""
        self.forward()

    def deflection_angle(self) -> float:
        """Chord angle of the flexible part from the tool axis (rad)."""
        return chord(self.layout(), self.data.ptr)[0]

    def deflection_rate(self) -> float:
        """Rate of the chord angle (rad/s)."""
        return chord(self.layout(), self.data.ptr)[1]

    def tip_position(self) -> np.ndarray:
        """World position of the tip site (m)."""
        return self.named.data.site_xpos["tip_site"].copy()

    def base_position(self) -> float:
        """Slider position of the base (m)."""
        return float(self.named.data.qpos["slider"][0])

    def base_velocity(self) -> float:
        """Slider velocity of the base (m/s)."""
        return float(self.named.data.qvel["slider"][0])

    def tissue_force(self, applied: float = 0.0) -> float:
        """Tissue force on the tip: the touch sensor, or ``applied`` in ideal mode (N)."""
        return measured_force(self.layout(), self.data.ptr, applied)

    def design_values(self) -> tuple[float, float, float]:
        """``(M, m, l)`` read from the compiled model."""
        return design_values(self.model.ptr)

    def in_contact(self) -> bool | None:
        """Whether the tip touches the tissue (None: ideal force, no tissue body)."""
        return in_contact(self.layout(), self.data.ptr)

    def base_moment(self) -> float:
        """The tool's bending moment at its base (N m): the MJCF's base-moment sensor."""
        return float(base_moment(self.layout(), self.data.ptr.sensordata))

    def curvature(self) -> np.ndarray:
        """The curvature stations' readings (1/m, base first; NaN where a chain has none)."""
        return curvature(self.layout(), self.data.ptr.sensordata)


class ForceRejection(base.Task):
    """Keep the tool straight while the tissue force follows a random profile.

    Every random choice (initial deflection and base position, the force
    profile's coefficients) is drawn from the task's random state in
    `initialize_episode`.
    """

    def __init__(
        self,
        force_kind: str,
        random=None,
        randomize: dict | None = None,
        settings: ChainSettings | None = None,
    ) -> None:
        check_choice("force kind", force_kind, FORCE_KINDS)
        self._kind = force_kind
        self.force: ForceProfile = LinearForce()
        self._applied = 0.0
        self._settings = settings or ChainSettings(segments=_DEFAULT_SEGMENTS)
        self._randomize = check_randomization(randomize, self._settings)
        #: The episode's drawn parameters (`vaisdc_mj.sim.randomize`; empty: none).
        self.parameters: dict[str, float] = {}
        #: The model fields the episode's parameters changed, with their values.
        self.fields: dict[str, np.ndarray] = {}
        #: The nominal values of every model field an episode's draws have changed.
        self.nominal: dict[str, np.ndarray] = {}
        super().__init__(random=random)

    def _randomize_chain(self, physics: Physics) -> None:
        # Restore the nominal chain, then give the model the episode's drawn one.
        m = physics.model.ptr
        for name, value in self.nominal.items():
            getattr(m, name)[...] = value
        self.parameters = draw_parameters(self._randomize, self.random)
        scale = self.parameters.get("force_scale")
        if scale is not None:
            self.force = ScaledForce(self.force, scale)
        self.fields = episode_fields(m, self._settings, self.parameters)
        for name, value in self.fields.items():
            self.nominal.setdefault(name, np.array(getattr(m, name)))
            getattr(m, name)[...] = value

    def _draw_force(self) -> ForceProfile:
        r = self.random
        if self._kind == "linear":
            return LinearForce(a=float(r.uniform(0.2, 0.6)), b=float(r.uniform(0.8, 1.5)))
        if self._kind == "runout":
            return RunoutForce.from_seed(int(r.randint(2**31 - 1)), _PROFILE_HORIZON)
        return ImpulseTrainForce(
            base=float(r.uniform(1.0, 2.0)),
            amplitude=float(r.uniform(2.0, 4.0)),
            period=float(r.uniform(1.5, 2.5)),
            width=0.1,
            start=float(r.uniform(0.5, 1.5)),
        )

    def initialize_episode(self, physics: Physics) -> None:
        """Draw the force profile and the initial design state; preload the tissue."""
        self.force = self._draw_force()
        x0 = float(self.random.uniform(-0.05, 0.05))
        th0 = float(self.random.uniform(0.03, 0.15)) * (1 if self.random.rand() < 0.5 else -1)
        if self._randomize:  # drawn after the rest: an unrandomised task draws as it did
            self._randomize_chain(physics)
        set_design_state(
            physics.layout(),
            physics.model.ptr,
            physics.data.ptr,
            (x0, th0, 0.0, 0.0),
            self.force(0.0),
        )
        self._applied = float(self.force(0.0))
        physics.force_profile = self.force
        set_tissue_force(physics.layout(), physics.data.ptr, self._applied)
        super().initialize_episode(physics)

    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        """One normalised base-force action in [-1, 1] (the tissue press is the task's).

        The bounds are one per action, as dm_control's tasks give them.
        """
        lo, hi = physics.model.actuator_ctrlrange[physics.layout().motor]
        return specs.BoundedArray(
            shape=(1,), dtype=float, minimum=np.array([lo]), maximum=np.array([hi]), name="motor"
        )

    def before_step(self, action: np.ndarray, physics: Physics) -> None:
        """Set the motor (clipped to its ctrlrange); the force is applied per physics step."""
        lay = physics.layout()
        physics.data.ctrl[lay.motor] = motor_control(lay, physics.model.actuator_ctrlrange, action)

    def after_step(self, physics: Physics) -> None:
        """Remember the force now applied (ideal mode measures it)."""
        self._applied = float(self.force(physics.data.time))
        super().after_step(physics)

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        """Position ``[x, theta]``, velocity ``[xdot, thetadot]`` and the measured tissue force."""
        d = physics.data
        return observation(physics.layout(), d.qpos, d.qvel, d.sensordata, self._applied)

    def get_reward(self, physics: Physics) -> float:
        """Straight tool, base near the origin, small control; in [0, 1] (`reward`)."""
        return reward(physics.layout(), physics.data.qpos, physics.data.qvel, physics.data.ctrl)

    def get_termination(self, physics: Physics) -> float | None:
        """Discount 0 when the tool collapses or loses the tissue (`termination`)."""
        d = physics.data
        return termination(physics.layout(), d.qpos, d.qvel, d.geom_xpos)


# The task's signals as functions of one simulation's arrays (an MjData's fields or a
# batch's rows), so that a batch of episodes (`vaisdc_mj.sim.suite.task_batch`) computes them with
# the same arithmetic as the environment.


def signals(
    lay: ChainLayout, qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray, applied: float
) -> np.ndarray:
    """``[x, theta, xdot, thetadot, f]``: the observation's values, in its order.

    The tissue force ``f`` is the touch sensor, or ``applied`` (N) with the ideal tissue.
    """
    th, thd = chord_rows(lay, qpos, qvel)
    f = applied if lay.ideal else float(sensordata[lay.touch])
    return np.array([float(qpos[lay.slider_q]), th, float(qvel[lay.slider_v]), thd, f])


def observation(
    lay: ChainLayout, qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray, applied: float
) -> collections.OrderedDict:
    """The observation: ``position`` ``[x, theta]``, ``velocity``, ``tissue_force`` (`signals`)."""
    v = signals(lay, qpos, qvel, sensordata, applied)
    obs = collections.OrderedDict()
    obs["position"] = v[0:2]
    obs["velocity"] = v[2:4]
    obs["tissue_force"] = v[4:5]
    return obs


def rewards_of(theta: np.ndarray, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The reward for each chord angle, base position and normalised motor control.

    Straight tool, base near the origin, small control; in [0, 1]. Computed on arrays,
    one simulation's or a batch's: numpy's array arithmetic is the same for one
    element as for many, while on a Python float it may differ in the last bit.
    """
    straight = rewards.tolerance(theta, bounds=(-0.01, 0.01), margin=0.3, sigmoid="gaussian")
    centered = (1.0 + rewards.tolerance(x, margin=1.0)) / 2.0
    small = rewards.tolerance(u, margin=1.0, value_at_margin=0.0, sigmoid="quadratic")
    return straight * centered * (4.0 + small) / 5.0


def reward(lay: ChainLayout, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray) -> float:
    """One simulation's reward (`rewards_of`)."""
    th = chord_rows(lay, qpos, qvel)[0]
    x, u = float(qpos[lay.slider_q]), float(ctrl[lay.motor])
    return float(rewards_of(np.array([th]), np.array([x]), np.array([u]))[0])


def termination(
    lay: ChainLayout, qpos: np.ndarray, qvel: np.ndarray, geom_xpos: np.ndarray
) -> float | None:
    """One simulation's discount 0 (the episode ends) or None (`ends`)."""
    th = chord_rows(lay, qpos, qvel)[0]
    return ends(th, None if lay.ideal else contact_from_xpos(lay, geom_xpos))


def ends(theta: float, contact: bool | None) -> float | None:
    """Discount 0 when the tool collapses or loses the tissue, else None (go on).

    Collapse: ``|theta| >= pi/2``. Contact lost (``contact`` False; None: ideal
    tissue): the tip no longer touches the tissue, so what follows would be a tool
    in free air, not force rejection. One simulation's `ends_rows`.
    """
    lost = None if contact is None else np.array([contact])
    return 0.0 if ends_rows(np.array([theta]), lost)[0] else None


def ends_rows(theta: np.ndarray, contact: np.ndarray | None) -> np.ndarray:
    """Whether the task ends each episode (`ends`) of a batch's chord angles and contacts."""
    out = np.abs(theta) >= math.pi / 2
    return out if contact is None else out | ~np.asarray(contact, dtype=bool)


def motor_control(lay: ChainLayout, ctrlrange: np.ndarray, action: np.ndarray | float) -> float:
    """The motor's control for a normalised ``action`` (an action array or its value), clipped."""
    return float(motor_controls(lay, ctrlrange, np.asarray(action, dtype=float).ravel()[:1])[0])


def motor_controls(lay: ChainLayout, ctrlrange: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """`motor_control` of each normalised action of a batch: clipped to the ctrlrange."""
    lo, hi = ctrlrange[lay.motor]
    return np.minimum(np.maximum(actions, lo), hi)


def _make(
    force_kind,
    *,
    time_limit,
    random,
    segments,
    tissue,
    base,
    environment_kwargs,
    randomize=None,
    model=None,
    chain=None,
):
    # Every task factory's arguments, by name (the factories pass their locals()).
    from vaisdc_mj.model.configtools import from_mapping

    extra = dict(chain or {})
    base_fields = {"segments": segments, "tissue": tissue, "base": base, "model": model}
    clash = sorted(set(extra) & set(base_fields))
    if clash:
        raise ConfigError(f"chain[{clash[0]!r}] is a task argument of its own; give it as one")
    settings = from_mapping(ChainSettings, {**base_fields, **extra}, "chain")
    physics = Physics.from_xml_string(*_scene(settings))  # (the chain built once, checked)
    task = ForceRejection(force_kind, random=random, randomize=randomize, settings=settings)
    kwargs = {"control_timestep": _CONTROL_TIMESTEP, **(environment_kwargs or {})}
    return control.Environment(physics, task, time_limit=time_limit, **kwargs)


@SUITE.add("benchmarking", "paper")
def linear_force(
    time_limit: float = DEFAULT_TIME_LIMIT,
    random=None,
    segments: int | None = _DEFAULT_SEGMENTS,
    tissue: str = _DEFAULT_TISSUE,
    base: str = _DEFAULT_BASE,
    environment_kwargs: dict | None = None,
    randomize: dict | None = None,
    model: str | None = None,
    chain: dict | None = None,
) -> control.Environment:
    """The paper's linearly varying tissue force ``f = a t + b`` (random a, b)."""
    return _make("linear", **locals())


@SUITE.add("benchmarking", "paper")
def runout_force(
    time_limit: float = DEFAULT_TIME_LIMIT,
    random=None,
    segments: int | None = _DEFAULT_SEGMENTS,
    tissue: str = _DEFAULT_TISSUE,
    base: str = _DEFAULT_BASE,
    environment_kwargs: dict | None = None,
    randomize: dict | None = None,
    model: str | None = None,
    chain: dict | None = None,
) -> control.Environment:
    """The paper's discrete "runout" force (levels and switching times drawn)."""
    return _make("runout", **locals())


@SUITE.add("benchmarking")
def impulse_force(
    time_limit: float = DEFAULT_TIME_LIMIT,
    random=None,
    segments: int | None = _DEFAULT_SEGMENTS,
    tissue: str = _DEFAULT_TISSUE,
    base: str = _DEFAULT_BASE,
    environment_kwargs: dict | None = None,
    randomize: dict | None = None,
    model: str | None = None,
    chain: dict | None = None,
) -> control.Environment:
    """A base force with periodic pulses (random base, amplitude, period)."""
    return _make("impulse", **locals())
