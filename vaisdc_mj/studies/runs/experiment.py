"""Experiment configuration and the ``compare`` driver.

A run is described by a frozen `CompareConfig` (model, scenario, plant,
controllers and their settings, seed); the config is saved next to every
result. Results are written as each controller finishes, so a failure later in
the list loses nothing already computed.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vaisdc_mj.controllers import CONTROLLERS, controller_settings, make_controller
from vaisdc_mj.controllers.base import Controller
from vaisdc_mj.model.configtools import from_mapping, to_plain
from vaisdc_mj.model.design import DesignModel
from vaisdc_mj.model.design_files import DESIGN_MODELS, load_design_model
from vaisdc_mj.model.errors import ConfigError, check_choice
from vaisdc_mj.model.params import ModelParams
from vaisdc_mj.model.provenance import environment, write_json, write_table
from vaisdc_mj.sim.metrics import MetricSettings, compute_metrics, timings
from vaisdc_mj.sim.plants import PLANTS, PaperPlantSettings, Plant, plant_options
from vaisdc_mj.sim.plants import make_plant as _build_plant
from vaisdc_mj.sim.scenarios import Scenario, get_scenario, scenario_from_mapping
from vaisdc_mj.sim.simulation import Trajectory, simulate

__all__ = [
    "CompareConfig",
    "config_from_mapping",
    "make_plant",
    "run_compare",
    "config_controller",
    "check_controllers",
    "dry_run",
    "with_duration",
    "compare_summary",
    "parse_controllers",
]


@dataclass(frozen=True)
class CompareConfig:
    """Everything one ``compare`` run depends on.

    Attributes:
        scenario: The scenario.
        controllers: Controller variant names, in run order.
        model: Parameters of the paper model (plant and design model).
        plant: Plant kind, a key of `vaisdc_mj.sim.plants.PLANTS` (``"paper"``: the ODE,
            ``"mujoco"``: the soft-tool chain).
        plant_settings: That plant's settings (`PaperPlantSettings`, `ChainSettings`, ...).
        overrides: Per-controller settings overrides (name -> {setting: value}).
        metrics: Metric thresholds.
        design: Kind of design model the controllers are designed on (a key of
            `vaisdc_mj.model.design_files.DESIGN_MODELS`): ``paper`` from the plant's design values,
            or the kind of ``design_file``.
        design_file: A design-model file (`vaisdc-mj identify`); its kind sets ``design``.
        designs: Per-controller design-model files (``[controllers.<name>] design_model``),
            overriding ``design`` for those controllers.
        design_model: The model read from ``design_file`` (read here, once, when not given).
        design_models: The models of ``designs``, by controller (read here likewise).
    """

    scenario: Scenario = field(default_factory=lambda: get_scenario("linear"))
    controllers: tuple[str, ...] = ("pid", "lqr", "mpc")
    model: ModelParams = field(default_factory=ModelParams)
    plant: str = "paper"
    plant_settings: Any = field(default_factory=PaperPlantSettings)
    overrides: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()
    metrics: MetricSettings = field(default_factory=MetricSettings)
    design: str = "paper"
    design_file: str | None = None
    designs: tuple[tuple[str, str], ...] = ()
    design_model: DesignModel | None = field(default=None, compare=False, repr=False)
    design_models: dict[str, DesignModel] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        check_choice("design model", self.design, DESIGN_MODELS)
        if self.design_file is not None:
            model = self.design_model or load_design_model(self.design_file)  # before any run
            model.check_period(self.scenario.dt)
            kind = model.kind
            if self.design not in ("paper", kind):
                raise ConfigError(f"design = {self.design!r} but {self.design_file!r} is {kind!r}")
            object.__setattr__(self, "design", kind)
            object.__setattr__(self, "design_model", model)
        elif DESIGN_MODELS[self.design].build is None:
            raise ConfigError(
                f"a {self.design!r} design model needs its file (--design-model FILE)"
            )
        loaded = {}
        for name, path in self.designs:
            check_choice("controller", name, CONTROLLERS)
            model = self.design_models.get(name) or load_design_model(path)
            model.check_period(self.scenario.dt)  # checked now
            loaded[name] = model
        object.__setattr__(self, "design_models", loaded)
        if not self.controllers:
            raise ConfigError(
                "no controllers given; expected at least one of: " + ", ".join(CONTROLLERS)
            )
        for name in self.controllers:
            check_choice("controller", name, CONTROLLERS)
        if len(set(self.controllers)) != len(self.controllers):
            raise ConfigError(f"controllers {list(self.controllers)!r} repeat a name")
        check_choice("plant", self.plant, PLANTS)
        want = PLANTS[self.plant].settings
        if not isinstance(self.plant_settings, want):
            raise ConfigError(f"plant {self.plant!r} needs {want.__name__}")
        for name, ov in self.overrides:
            controller_settings(name, dict(ov))  # validates names, types and ranges now

    def design_for(self, name: str, plant: Plant) -> DesignModel:
        """What controller ``name`` is designed on.

        Its own file's model, else the config's, else the plant's paper model.
        """
        own = self.design_models.get(name) or self.design_model
        if own is not None:
            return own
        return DESIGN_MODELS[self.design].build(plant.design_params)

    def override(self, name: str) -> dict[str, Any]:
        """Return the settings overrides of controller ``name``."""
        return next((dict(ov) for n, ov in self.overrides if n == name), {})

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready description, including each controller's full settings."""
        return {
            "scenario": self.scenario.to_dict(),
            "controllers": list(self.controllers),
            "controller_settings": {
                n: to_plain(controller_settings(n, self.override(n))) for n in self.controllers
            },
            "model": to_plain(self.model)
            if PLANTS[self.plant].uses_model
            else "read from the MJCF",
            "plant": self.plant,
            "plant_settings": to_plain(self.plant_settings),
            "metrics": to_plain(self.metrics),
            "design": self.design,
            "design_file": self.design_file,
            "designs": {n: p for n, p in self.designs},
        }


def parse_controllers(text: str) -> tuple[str, ...]:
    """Split a comma-separated controller list and check every name."""
    from vaisdc_mj.model.configtools import split_list

    names = split_list("--controllers", text)
    if not names:
        raise ConfigError(f"--controllers {text!r} names no controller")
    for n in names:
        check_choice("controller", n, CONTROLLERS)
    return names


def config_from_mapping(
    data: Mapping[str, Any],
    *,
    scenario: str | None = None,
    controllers: Sequence[str] | None = None,
    seed: int | None = None,
    plant: str | None = None,
    plant_overrides: Mapping[str, Any] | None = None,
    design_model_file: str | Path | None = None,
) -> CompareConfig:
    """Build a `CompareConfig` from a TOML document and command-line choices.

    Tables: ``[model]``, ``[scenario]`` (with ``preset`` and ``[scenario.force]``),
    ``[plant]``, ``[metrics]``, ``[controllers.<name>]``; a top-level
    ``controllers = [...]`` list. Command-line values win over the file.

    Long: every table of a config file read and checked in one pass, so that an unknown key
    anywhere is one error.
    """
    data = dict(data)
    allowed = {"model", "scenario", "plant", "metrics", "controllers", "design"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(
            f"unknown config table {unknown[0]!r}; allowed: {', '.join(sorted(allowed))}"
        )
    model = from_mapping(ModelParams, _table(data, "model"), "model")
    sc_table = _table(data, "scenario")
    if scenario is not None:
        sc_table["preset"] = scenario
    sc = scenario_from_mapping(sc_table, seed=seed)
    plant_table = _table(data, "plant")
    kind = plant_table.pop("kind", "paper")
    if plant is not None:
        kind = plant
    settings = plant_options(kind, plant_table, plant_overrides)
    metrics = from_mapping(MetricSettings, _table(data, "metrics"), "metrics")
    design_table = _table(data, "design")
    design = design_table.pop("kind", "paper")
    design_file = design_table.pop("file", None)
    if design_file is not None and not isinstance(design_file, str):
        raise ConfigError(f"design.file={design_file!r}; expected a path string")
    if not isinstance(design, str):
        raise ConfigError(f"design.kind={design!r}; expected one of: {', '.join(DESIGN_MODELS)}")
    if design_table:
        raise ConfigError(f"unknown setting design.{sorted(design_table)[0]}; allowed: file, kind")
    if design_model_file is not None:
        design_file = str(design_model_file)
    ctrl = data.get("controllers", {})
    names: list[str] | None = None
    overrides: list[tuple[str, tuple[tuple[str, Any], ...]]] = []
    designs: list[tuple[str, str]] = []
    if isinstance(ctrl, list):
        names = _names(ctrl, "controllers")
    elif isinstance(ctrl, Mapping):
        ctrl = dict(ctrl)
        listed = ctrl.pop("use", None)
        if listed is not None:
            names = _names(listed, "controllers.use")
        for name, table in ctrl.items():
            check_choice("controller", name, CONTROLLERS)
            if not isinstance(table, Mapping):
                raise ConfigError(f"controllers.{name} must be a table of settings")
            table = dict(table)
            path = table.pop("design_model", None)
            if path is not None:
                if not isinstance(path, str):
                    raise ConfigError(f"controllers.{name}.design_model={path!r}; expected a path")
                designs.append((name, path))
            overrides.append((name, tuple(sorted(table.items()))))
    else:
        raise ConfigError("controllers must be a list of names or a table")
    if controllers is not None:
        names = list(controllers)
    return CompareConfig(
        scenario=sc,
        controllers=tuple(names) if names is not None else CompareConfig.controllers,
        model=model,
        plant=kind,
        plant_settings=settings,
        overrides=tuple(overrides),
        metrics=metrics,
        design=design,
        design_file=design_file,
        designs=tuple(designs),
    )


def _names(values: Any, where: str) -> list[str]:
    """A list of controller names from a config file: strings only, each one registered."""
    if not isinstance(values, list):
        raise ConfigError(f"{where}={values!r}; expected a list of controller names")
    for v in values:
        if not isinstance(v, str):
            raise ConfigError(
                f"{where} holds {v!r}, not a controller name; expected strings from: "
                + ", ".join(CONTROLLERS)
            )
        check_choice("controller", v, CONTROLLERS)
    return list(values)


def _table(data: Mapping[str, Any], key: str) -> dict[str, Any]:
    v = data.get(key, {})
    if not isinstance(v, Mapping):
        raise ConfigError(f"config entry {key!r} must be a table")
    return dict(v)


def make_plant(config: CompareConfig) -> Plant:
    """Build the plant the config names (through the plant registry)."""
    return _build_plant(config.plant, config.plant_settings, config.model)


def config_controller(config: CompareConfig, name: str, plant: Plant) -> Controller:
    """Controller ``name`` of ``config`` for ``plant``, on `CompareConfig.design_for`'s model."""
    dm = config.design_for(name, plant)
    return make_controller(name, dm, config.scenario.dt, config.override(name))


def check_controllers(config: CompareConfig) -> None:
    """Check the scenario on the plant and build every controller of ``config`` once on it.

    A design model a controller cannot take (a model set for the MPC, a full-state
    model for the PID) is its one-line `ConfigError`, raised before a command writes
    anything.
    """
    plant = make_plant(config)
    plant.check_scenario(config.scenario)  # (its control period against the plant's timestep)
    for name in config.controllers:
        dry_run(plant, config_controller(config, name, plant), config.scenario)


def with_duration(config: CompareConfig, duration: float | None) -> CompareConfig:
    """``config`` with its scenario ``duration`` s long (None: as it is), checked."""
    if duration is None:
        return config
    import dataclasses

    from vaisdc_mj.model.configtools import replace_checked

    sc = replace_checked(config.scenario, "--duration", duration=duration)
    return dataclasses.replace(config, scenario=sc)


def compare_summary(metrics: Mapping[str, Any]) -> str:
    """One line per controller of a `run_compare` record: settling, IAE, energy, contact."""
    lines = []
    for name, m in metrics["controllers"].items():
        st = m["settling_time"]
        kept = m.get("contact_kept")
        lost = m.get("contact_lost_at")
        contact = "n/a" if kept is None else ("kept" if kept else f"lost at {lost:.3g}s")
        settle = "never" if st is None else f"{st:.2f}s"
        lines.append(
            f"{name:16s} settling={settle:>8s} IAE={m['iae']:.4f} "
            f"energy={m['energy']:.1f} stable={m['stable']} contact={contact} "
            f"qp_failures={m['qp_failures']} ({m['termination']})"
        )
    return "\n".join(lines)


def dry_run(plant: Plant, controller: Controller, scenario: Any) -> None:
    """One control period of ``controller`` on ``plant``: what fails at the first call fails here.

    A controller that cannot read the plant (a full-state model of another chain's
    size, a sensor its design model has no row for) raises its one-line `ConfigError`
    here, before a command writes anything; numerical trouble in that period is left
    to the run, which reports it.
    """
    import dataclasses

    # As many periods as the longest delay, plus one: the scenario refuses a delay past
    # its run's end, and a delayed channel's first reading comes after it.
    delays = [scenario.input_delay, *(m.delay for _, m in scenario.sensors)]
    periods = min(1 + max(delays), scenario.n_steps)
    simulate(plant, controller, dataclasses.replace(scenario, duration=periods * scenario.dt))


def run_compare(
    config: CompareConfig,
    out: Path | None = None,
    *,
    figures: bool = True,
    progress: Callable[[str], None] | None = None,
) -> tuple[dict[str, Any], dict[str, Trajectory]]:
    """Run every controller of ``config``; write results under ``out`` when given.

    Writes ``metrics.json`` (deterministic), ``timings.json`` (wall clock),
    ``trajectories/<name>.npz`` and ``figures/*.png``.
    """
    plant = make_plant(config)
    plant.check_scenario(config.scenario)  # before any run: nothing half-done on a bad scenario
    if out is not None:  # an earlier run's results never sit beside this one's
        for stale in ("metrics.json", "timings.json", "metrics.csv", "metrics.parquet"):
            (out / stale).unlink(missing_ok=True)
        for stale in (out / "trajectories").glob("*.npz"):
            stale.unlink()
    metrics: dict[str, Any] = {
        "controllers": {},
        "config": config.to_dict(),
        "plant": plant.describe(),
        **environment(),
    }
    times: dict[str, Any] = {"controllers": {}}
    trajs: dict[str, Trajectory] = {}
    for name in config.controllers:
        if progress:
            progress(f"{config.scenario.name}: {name}")
        ctrl = config_controller(config, name, plant)
        tr = simulate(plant, ctrl, config.scenario)
        trajs[name] = tr
        metrics["controllers"][name] = compute_metrics(tr, config.metrics)
        if hasattr(ctrl, "run_statistics"):  # an observer's: estimation error, innovations
            metrics["controllers"][name]["estimation"] = ctrl.run_statistics(tr.z)
        times["controllers"][name] = timings(tr)
        if out is not None:
            (out / "trajectories").mkdir(parents=True, exist_ok=True)
            tr.save(out / "trajectories" / f"{name}.npz")
    if out is not None:  # once, complete: a killed run leaves no metrics.json at all
        write_json(out / "metrics.json", metrics)
        write_json(out / "timings.json", times)
        rows = [{"controller": n, **m} for n, m in metrics["controllers"].items()]
        write_table(out / "metrics", rows)
    if out is not None and figures:
        from vaisdc_mj.media.figures import plot_comparison

        plot_comparison(trajs, out / "figures", title=config.scenario.name, params=config.model)
    return metrics, trajs
