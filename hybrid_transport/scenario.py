"""Scenario files: one TOML file defines a run, validated completely before anything runs.

A scenario names the objects, the randomization ranges, the task, the simulation rates, the
safety filter and command filters, the controller, the evaluation protocol and the outputs.
Every section is a frozen dataclass below; its fields are the allowed keys, with their types,
defaults and ranges. Unknown keys, wrong types and out-of-range values raise
:class:`ScenarioError` naming the key (``sim.timestep``) and what is allowed.

Example (see ``scenarios/`` for complete files)::

    name = "quickstart"
    [objects]
    names = ["bar", "hexagon"]
    [sim]
    num_envs = 8
    [controller]
    name = "scripted"
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hybrid_transport.command_filters import CommandFilterChain
from hybrid_transport.kinematics.qp import DEFAULT_SOLVER, SOLVERS
from hybrid_transport.object_catalog import CatalogError, ObjectSpec, load_catalog, parse_object

if TYPE_CHECKING:
    from hybrid_transport.kinematics.safety_filter import SafetyFilterConfig

SEEN_SHAPES = ("bar", "cylinder", "board")


class ScenarioError(ValueError):
    """A scenario file is malformed; the message names the key and what is allowed."""


def _range(lo: float, hi: float, *, lo_open: bool = False) -> dict:
    return {"range": (lo, hi, lo_open)}


@dataclass(frozen=True)
class ObjectsSection:
    """Which objects episodes sample from, and the privileged one-hot vocabulary."""

    names: tuple[str, ...] = SEEN_SHAPES
    #: shapes of the privileged one-hot (the training shapes); an object outside it gets an all-zero one-hot
    one_hot_shapes: tuple[str, ...] = SEEN_SHAPES
    #: inline catalog entries, same format as ``models/objects.toml`` tables
    inline: dict = field(default_factory=dict)
    #: another catalog file (default: the shipped models/objects.toml)
    catalog: str = ""


@dataclass(frozen=True)
class RandomizationSection:
    """Uniform ranges [low, high] sampled per episode (paper values by default)."""

    table_height: tuple[float, float] = field(default=(0.3, 0.6), metadata=_range(0.2, 0.7))
    mass: tuple[float, float] = field(default=(0.2, 1.0), metadata=_range(0.0, 1.2, lo_open=True))
    friction: tuple[float, float] = field(default=(0.5, 1.0), metadata=_range(0.05, 2.0))


@dataclass(frozen=True)
class TaskSection:
    goal: tuple[float, float, float] = (0.0, 0.4, 0.8)
    success_radius: float = field(default=0.1, metadata=_range(0.0, 1.0, lo_open=True))
    episode_seconds: float = field(default=12.0, metadata=_range(0.0, 600.0, lo_open=True))
    #: the object counts as lifted once it is this far above its resting height
    lift_height: float = field(default=0.05, metadata=_range(0.0, 0.5, lo_open=True))


@dataclass(frozen=True)
class SimSection:
    """Physics and control rates. Defaults: 5 ms physics step, 50 ms control period (10 substeps).

    5 ms is the largest step at which the grip holds as well as at 2 ms (hold slip 1.42 mm at
    both, ``hybrid-transport bench physics``) and the servos stay stable under ``implicitfast``;
    it makes the batch 2.5 times cheaper to step than 2 ms. 20 Hz control is the rate of the
    robot's velocity interface and leaves the QP and the policy well inside the period.
    """

    timestep: float = field(default=0.005, metadata=_range(0.0, 0.01, lo_open=True))
    control_period: float = field(default=0.05, metadata=_range(0.0, 1.0, lo_open=True))
    num_envs: int = field(default=16, metadata=_range(1, 4096))
    threads: int = field(default=2, metadata=_range(1, 64))

    @property
    def substeps(self) -> int:
        return int(round(self.control_period / self.timestep))


@dataclass(frozen=True)
class RobotsSection:
    #: |x| of each robot's base from the table centre at the start of an episode
    standoff: float = field(default=0.78, metadata=_range(0.55, 1.5))


@dataclass(frozen=True)
class ObservationSection:
    #: a fingertip force change (N) between control steps beyond this is +1 / -1 in the ternary signal
    force_threshold: float = field(default=0.5, metadata=_range(0.0, 100.0, lo_open=True))
    #: a finger reads "closed" once its opening is below this (m; open is 0.06, fully closed 0)
    finger_closed_below: float = field(default=0.05, metadata=_range(0.0, 0.065, lo_open=True))
    #: standard deviation of Gaussian noise on the observed object position (m), as from motion capture
    object_position_noise: float = field(default=0.0, metadata=_range(0.0, 0.1))


@dataclass(frozen=True)
class SafetyFilterSection:
    enabled: bool = True
    solver: str = DEFAULT_SOLVER
    #: keep the lowest corners of the finger pads and of the palm this far above the episode's table
    #: top (m); negative: no table half-space. 1 mm: the pads are kept off the table while a grasp
    #: (pads' lowest corners a few mm above the table, see tests/test_safety_filter.py) stays clear of it
    table_clearance: float = field(default=0.001, metadata=_range(-1.0, 0.5))
    #: distance (m or rad) the filter keeps the joints' commanded motion from their limits, so that the
    #: servos' overshoot (measured up to 0.01 rad at full speed) stays inside the limits
    position_margin: float = field(default=0.02, metadata=_range(0.0, 0.2))
    #: further SafetyFilterConfig fields (twist_weight, joint_weight, max_acceleration, position_gain, ...)
    options: dict = field(default_factory=dict)


@dataclass(frozen=True)
class CommandFiltersSection:
    enabled: bool = False
    #: the chain's configuration (see hybrid_transport.command_filters.CONFIG_SCHEMA); dt is the control period
    chain: dict = field(default_factory=dict)


@dataclass(frozen=True)
class ControllerSection:
    name: str = "random"
    #: constructor options of the controller ``name``
    options: dict = field(default_factory=dict)
    #: options of other controllers, by name, for ``compare`` (e.g. ``{ mpc = { horizon = 15 } }``)
    options_for: dict = field(default_factory=dict)

    def options_of(self, controller: str) -> dict:
        """The options a run of ``controller`` gets from this scenario."""
        if controller in self.options_for:
            return dict(self.options_for[controller])
        return dict(self.options) if controller == self.name else {}


@dataclass(frozen=True)
class EvaluationSection:
    trials: int = field(default=10, metadata=_range(1, 1_000_000))
    seed: int = field(default=1000, metadata=_range(0, 2**31 - 1))


@dataclass(frozen=True)
class OutputSection:
    results_dir: str = "results"
    video: bool = False
    video_episodes: int = field(default=1, metadata=_range(0, 100))


@dataclass(frozen=True)
class Scenario:
    """A validated scenario; build one with :func:`load_scenario` or :func:`parse_scenario`."""

    name: str = "unnamed"
    description: str = ""
    objects: ObjectsSection = field(default_factory=ObjectsSection)
    randomization: RandomizationSection = field(default_factory=RandomizationSection)
    task: TaskSection = field(default_factory=TaskSection)
    sim: SimSection = field(default_factory=SimSection)
    robots: RobotsSection = field(default_factory=RobotsSection)
    observation: ObservationSection = field(default_factory=ObservationSection)
    safety_filter: SafetyFilterSection = field(default_factory=SafetyFilterSection)
    command_filters: CommandFiltersSection = field(default_factory=CommandFiltersSection)
    controller: ControllerSection = field(default_factory=ControllerSection)
    evaluation: EvaluationSection = field(default_factory=EvaluationSection)
    output: OutputSection = field(default_factory=OutputSection)
    #: resolved catalog (shipped catalog plus inline objects); filled in by parse_scenario
    catalog: dict = field(default_factory=dict, compare=False, repr=False)
    source: str = ""

    @property
    def episode_steps(self) -> int:
        return int(round(self.task.episode_seconds / self.sim.control_period))

    def object_specs(self) -> dict[str, ObjectSpec]:
        return {name: self.catalog[name] for name in self.objects.names}

    def safety_filter_config(self) -> "SafetyFilterConfig":
        """The kinematic layer's configuration for this scenario's safety filter."""
        from hybrid_transport.kinematics.safety_filter import HalfSpaceConfig, KeepOutConfig, SafetyFilterConfig

        section = self.safety_filter
        options = dict(section.options)
        for key, value in options.items():
            if isinstance(value, list):
                options[key] = tuple(value)
        if isinstance(options.get("keep_out"), dict):  # [safety_filter.options.keep_out] table
            options["keep_out"] = KeepOutConfig(**options["keep_out"])
        half_space = HalfSpaceConfig() if section.table_clearance >= 0 else None
        options.setdefault("position_margin", section.position_margin)
        return SafetyFilterConfig(solver=section.solver, half_space=half_space, **options)

    def replace(self, **sections: Any) -> "Scenario":
        """A copy with some sections (or top-level fields) replaced, e.g. ``replace(sim=...)``."""
        return dataclasses.replace(self, **sections)


def _describe(annotation: Any) -> str:
    origin = typing.get_origin(annotation)
    if origin is tuple:
        args = typing.get_args(annotation)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_describe(args[0])}"
        return f"a list of {len(args)} {_describe(args[0])}s"
    return {float: "number", int: "integer", bool: "boolean", str: "string", dict: "table"}.get(
        annotation, str(annotation)
    )


def _convert(value: Any, annotation: Any, key: str) -> Any:
    origin = typing.get_origin(annotation)
    wrong = ScenarioError(f"scenario key '{key}' must be {_describe(annotation)}, got {value!r}")
    if annotation is bool:
        if not isinstance(value, bool):
            raise wrong
        return value
    if annotation is int:
        if not isinstance(value, int) or isinstance(value, bool):
            raise wrong
        return value
    if annotation is float:
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            raise wrong
        return float(value)
    if annotation is str:
        if not isinstance(value, str):
            raise wrong
        return value
    if annotation is dict:
        if not isinstance(value, dict):
            raise wrong
        return value
    if origin is tuple:
        args = typing.get_args(annotation)
        if not isinstance(value, list):
            raise wrong
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{key}[{k}]") for k, v in enumerate(value))
        if len(value) != len(args):
            raise wrong
        return tuple(_convert(v, a, f"{key}[{k}]") for k, (v, a) in enumerate(zip(value, args)))
    raise TypeError(f"unsupported scenario annotation {annotation!r}")


def _check_range(value: Any, bounds: tuple, key: str) -> None:
    lo, hi, lo_open = bounds
    values = value if isinstance(value, tuple) else (value,)
    for v in values:
        below = v <= lo if lo_open else v < lo
        if below or v > hi:
            interval = f"{'(' if lo_open else '['}{lo}, {hi}]"
            raise ScenarioError(f"scenario key '{key}' = {value!r} is out of range: allowed {interval}")
    if isinstance(value, tuple) and len(value) == 2 and value[0] > value[1]:
        raise ScenarioError(f"scenario key '{key}' = {list(value)} must have low <= high")


def _build_section(cls: type, table: Any, path: str) -> Any:
    if not isinstance(table, dict):
        raise ScenarioError(f"scenario key '{path}' must be a table, got {table!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise ScenarioError(
            f"unknown scenario key '{path}.{unknown[0]}'; allowed in [{path}]: {', '.join(sorted(fields))}"
        )
    values = {}
    for name, value in table.items():
        key = f"{path}.{name}"
        converted = _convert(value, hints[name], key)
        if "range" in fields[name].metadata:
            _check_range(converted, fields[name].metadata["range"], key)
        values[name] = converted
    return cls(**values)


_SECTIONS = {
    "objects": ObjectsSection,
    "randomization": RandomizationSection,
    "task": TaskSection,
    "sim": SimSection,
    "robots": RobotsSection,
    "observation": ObservationSection,
    "safety_filter": SafetyFilterSection,
    "command_filters": CommandFiltersSection,
    "controller": ControllerSection,
    "evaluation": EvaluationSection,
    "output": OutputSection,
}
_TOP_LEVEL = {"name": str, "description": str}
SAFETY_SOLVERS = SOLVERS


def parse_scenario(document: dict[str, Any], source: str = "<memory>") -> Scenario:
    """Validate a parsed TOML document into a :class:`Scenario` (nothing runs on failure)."""
    unknown = sorted(set(document) - set(_SECTIONS) - set(_TOP_LEVEL))
    if unknown:
        allowed = ", ".join(sorted(set(_SECTIONS) | set(_TOP_LEVEL)))
        raise ScenarioError(f"unknown scenario key '{unknown[0]}'; allowed at the top level: {allowed}")
    values: dict[str, Any] = {}
    for name, kind in _TOP_LEVEL.items():
        if name in document:
            values[name] = _convert(document[name], kind, name)
    for name, cls in _SECTIONS.items():
        if name in document:
            values[name] = _build_section(cls, document[name], name)
    scenario = Scenario(**values, source=source)
    return _resolve(scenario)


def _resolve(scenario: Scenario) -> Scenario:
    """Cross-field checks and the object catalog (shipped plus inline entries)."""
    try:
        catalog = load_catalog(scenario.objects.catalog or None)
        for name, entry in scenario.objects.inline.items():
            catalog[name] = parse_object(name, entry)
    except CatalogError as error:
        raise ScenarioError(f"scenario objects: {error}") from error
    except FileNotFoundError as error:
        raise ScenarioError(f"scenario key 'objects.catalog': {error}") from error
    if not scenario.objects.names:
        raise ScenarioError("scenario key 'objects.names' must list at least one object")
    for key in ("names", "one_hot_shapes"):
        for name in getattr(scenario.objects, key):
            if name not in catalog:
                raise ScenarioError(
                    f"scenario key 'objects.{key}' names unknown object '{name}'; known: {', '.join(catalog)}"
                )
    sim = scenario.sim
    ratio = sim.control_period / sim.timestep
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ScenarioError(
            f"scenario key 'sim.control_period' = {sim.control_period} must be a whole multiple of "
            f"'sim.timestep' = {sim.timestep}"
        )
    if scenario.safety_filter.solver not in SAFETY_SOLVERS:
        raise ScenarioError(
            f"scenario key 'safety_filter.solver' = {scenario.safety_filter.solver!r}; allowed: {', '.join(SAFETY_SOLVERS)}"
        )
    try:
        scenario.safety_filter_config()
    except (TypeError, ValueError) as error:
        raise ScenarioError(f"scenario key 'safety_filter.options': {error}") from error
    if scenario.command_filters.enabled:
        try:
            CommandFilterChain.from_config(scenario.command_filters.chain, dt=sim.control_period)
        except ValueError as error:
            raise ScenarioError(f"scenario key 'command_filters.chain': {error}") from error
    goal_z = scenario.task.goal[2]
    if not 0.0 < goal_z <= 1.2:
        raise ScenarioError(f"scenario key 'task.goal' height {goal_z} is out of reach: allowed (0, 1.2] m")
    return dataclasses.replace(scenario, catalog=catalog)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"scenario file {path} does not exist")
    with open(path, "rb") as handle:
        try:
            document = tomllib.load(handle)
        except tomllib.TOMLDecodeError as error:
            raise ScenarioError(f"scenario {path}: not valid TOML: {error}") from error
    return parse_scenario(document, source=str(path))
