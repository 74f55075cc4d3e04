"""Plants behind one interface, and the registry that is their door.

``PLANTS`` maps a kind to its settings type and builder; `make_plant` is the
one way the drivers (``compare``, ``gap``, ``envelope``, sweeps, the dataset,
``render``) build a plant. A new plant is one module with a `Plant` subclass
and one entry here; nothing else needs an edit.

Example:
    >>> from vaisdc_mj.sim.plants import make_plant, plant_settings
    >>> plant = make_plant("mujoco", plant_settings("mujoco", {"segments": 5}))
    >>> plant.kind
    'mujoco'
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from vaisdc_mj.model.configtools import from_mapping
from vaisdc_mj.model.errors import ConfigError, check_choice
from vaisdc_mj.model.plugins import GROUPS, Lazy, Registry, resolve

if TYPE_CHECKING:
    from vaisdc_mj.model.params import ModelParams
    from vaisdc_mj.sim.plants.contract import Plant

# The plant classes are imported when first named (PEP 562): the registry's names and
# descriptions need none of them, so `vaisdc-mj list` imports neither MuJoCo nor numba.
_LAZY = {
    "Plant": "contract",
    "PlantState": "contract",
    "MujocoPlant": "mujoco_plant",
    "ChainSettings": "mujoco_model",
    "PaperPlant": "paper",
    "PaperPlantSettings": "paper",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(resolve(f"vaisdc_mj.sim.plants.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "Plant",
    "PlantState",
    "PaperPlant",
    "PaperPlantSettings",
    "MujocoPlant",
    "ChainSettings",
    "PlantEntry",
    "PLANTS",
    "register_plant",
    "make_plant",
    "plant_settings",
    "table_settings",
    "plant_options",
    "CAPABILITIES",
    "require_capability",
]


@dataclass(frozen=True)
class PlantEntry:
    """One registered plant kind.

    Attributes:
        settings: Its frozen settings dataclass (fields are the ``[plant]`` table's keys).
        build: ``build(settings, model)``: the plant; ``model`` is the ``[model]``
            table's `ModelParams`, which a plant that reads its constants from its
            own files (MJCF) ignores.
        description: One line for ``vaisdc-mj list``.
        uses_model: Whether the plant takes its masses and length from ``[model]``.
    """

    settings: type
    build: Callable[[Any, ModelParams], Plant]
    description: str
    uses_model: bool = False
    capabilities: frozenset[str] = frozenset()


#: What a plant may offer beyond the closed loop (`PlantEntry.capabilities`), and which
#: commands need it. Every command that needs none (compare, identify, make-dataset,
#: envelope, sweep) runs on any registered plant.
CAPABILITIES: dict[str, str] = {
    "mjmodel": "a compiled MuJoCo model of its full state (linearize, render)",
    "chain": "segments, base and tissue variants of the soft-tool chain (gap)",
}


def _as_plant_entry(name: str, obj: Any) -> PlantEntry:
    if not isinstance(obj, PlantEntry):
        raise ConfigError(f"plant {name!r} is a {type(obj).__name__}; expected a PlantEntry")
    return obj


#: The plant door: the paper ODE and the MuJoCo chain, `register_plant` additions and the
#: entry points of group ``vaisdc_mj.plants`` (each a `PlantEntry`).
PLANTS: Registry[PlantEntry] = Registry(
    "plant",
    GROUPS["plant"],
    {
        "paper": Lazy(
            "vaisdc_mj.sim.plants.entries:PAPER",
            "the paper's nonlinear ODE (the design model itself), integrated between samples",
        ),
        "mujoco": Lazy(
            "vaisdc_mj.sim.plants.entries:MUJOCO",
            "the soft-tool chain of N hinge segments pressed by compliant tissue "
            "(models/soft_tool)",
        ),
    },
    _as_plant_entry,
)


def register_plant(name: str, entry: PlantEntry) -> None:
    """Add a plant kind for this process (its settings type, builder and description)."""
    PLANTS.register(name, entry)


def plant_settings(kind: str, values: Mapping[str, Any] | None = None) -> Any:
    """The settings of plant ``kind`` built from ``values`` (checked: unknown keys refused)."""
    check_choice("plant", kind, PLANTS)
    return from_mapping(PLANTS[kind].settings, dict(values or {}), "plant")


def table_settings(table: Mapping[str, Any], kind: str | None = None) -> Any:
    """The settings a run's ``[plant]`` table names (its ``kind``, or ``kind``), checked.

    The one way a study turns a run config's plant table back into typed settings.

    Example:
        >>> table_settings({"kind": "mujoco", "segments": 3}).segments
        3
    """
    values = dict(table)
    name = values.pop("kind", None) or kind or "paper"
    return plant_settings(name, values)


def make_plant(kind: str, settings: Any = None, model: ModelParams | None = None) -> Plant:
    """Build a plant of ``kind`` (its default settings when ``settings`` is None)."""
    from vaisdc_mj.model.params import ModelParams

    check_choice("plant", kind, PLANTS)
    entry = PLANTS[kind]
    if settings is None:
        settings = entry.settings()
    if not isinstance(settings, entry.settings):
        raise ConfigError(
            f"plant {kind!r} needs {entry.settings.__name__}, not {type(settings).__name__}"
        )
    return entry.build(settings, model or ModelParams())


def plant_options(
    kind: str,
    table: Mapping[str, Any] | None = None,
    options: Mapping[str, Any] | None = None,
) -> Any:
    """The settings of plant ``kind`` from a config's ``[plant]`` table and command-line options.

    The one place plant options are parsed: every command passes its ``--segments``,
    ``--tissue``, ``--base`` (None: not given) here. An option the plant does not have is
    a one-line `ConfigError` naming the plants that have it; options override the table.

    Example:
        >>> plant_options("mujoco", {"segments": 3}, {"base": "free", "tissue": None}).base
        'free'
    """
    check_choice("plant", kind, PLANTS)
    values = dict(table or {})
    fields = {f.name for f in dataclasses.fields(PLANTS[kind].settings)}
    for key, value in (options or {}).items():
        if value is None:
            continue
        if key not in fields:
            have = [
                k
                for k, e in PLANTS.items()
                if key in {f.name for f in dataclasses.fields(e.settings)}
            ]
            flag = key.replace("_", "-")
            raise ConfigError(
                f"--{flag} applies to --plant {' or --plant '.join(have) or '(none)'} only "
                f"(plant is {kind!r})"
            )
        values[key] = value
    return plant_settings(kind, values)


def require_capability(kind: str, capability: str, command: str) -> None:
    """Refuse, in one line, to run ``command`` on plant ``kind`` if it lacks ``capability``.

    Example:
        >>> try:
        ...     require_capability("paper", "mjmodel", "render")
        ... except ConfigError as e:
        ...     print(str(e).split("; ")[1])
        plant 'paper' lacks it (plants that have it: mujoco)
    """
    check_choice("plant", kind, PLANTS)
    if capability in PLANTS[kind].capabilities:
        return
    have = [k for k, e in PLANTS.items() if capability in e.capabilities]
    raise ConfigError(
        f"{command} needs a plant with {CAPABILITIES[capability]} (capability {capability!r}); "
        f"plant {kind!r} lacks it (plants that have it: {', '.join(have) or 'none'})"
    )
