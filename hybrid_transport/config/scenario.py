"""Scenario files: one TOML file defines a run, validated completely before anything runs.

A scenario names the objects, the randomization ranges (servo variation included), the task, the
simulation rates, the sensor models, the safety filter and command filters, the controller, the
evaluation protocol and the outputs.
Every section is a frozen dataclass below; its fields are the allowed keys, with their types,
defaults and ranges (:mod:`hybrid_transport.config.schema`). Unknown keys, wrong types, non-finite
numbers and out-of-range values raise :class:`ScenarioError` naming the key path
(``safety_filter.options.max_acceleration[2]``), what was found and what is allowed. Cross-field and
machine bounds are checked too: threads and environments within this machine
(:mod:`hybrid_transport.machine_limits`), the goal within the robots' workspace, the command-filter chain
(even when disabled) with a latency of at most a second and a deadband below the velocity limit, the objects'
grasp geometry, the sensors' rates within the physics rate (:mod:`hybrid_transport.deploy.sensor_models`), and a
relative ``output.results_dir`` that stays inside the working directory
(:mod:`hybrid_transport.output_dir`). Controllers'
options are checked by :func:`controllers.registry.check_controller_section`, which knows the controllers.
:func:`with_deployment` gives a scenario another one's command pipeline and sensors (a training run through the
real robots' chain, :mod:`hybrid_transport.deploy.domain_randomization`), checked against its rates.

Paths: a file the scenario reads (``objects.catalog``, a controller's ``checkpoint``: keys with
:func:`~hybrid_transport.config.schema.file_path` metadata) is taken, when relative, from the scenario file's folder
(``Scenario.folder``), so that a scenario means the same file wherever the command runs (the shipped ones name
``../checkpoints/...``); a missing one is refused naming the key's value and the resolved path. Where a run writes
(``output.results_dir``) is an output, and outputs follow the usual convention of command-line tools: a relative
results folder is taken from the working directory.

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
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hybrid_transport.config.schema import (
    InputError,
    ScenarioError,
    bounded,
    check_name,
    check_table,
    convert,
    file_path,
    one_of,
    read_toml,
    resolve_file_paths,
)
from hybrid_transport.deploy.command_filters import DEFAULT_COMPONENTS, CommandFilterChain
from hybrid_transport.deploy.safety_zones import BASE_RADIUS, parse_zones
from hybrid_transport.deploy.sensor_models import SensorSettings, parse_sensors
from hybrid_transport.kinematics.batch_kinematics import BACKENDS
from hybrid_transport.kinematics.qp import DEFAULT_SOLVER, SOLVERS
from hybrid_transport.kinematics.robot_model import VELOCITY_SCALE
from hybrid_transport.machine_limits import ENVS_PER_CPU, MAX_ENVS, MAX_TRIALS, cpu_count, max_envs
from hybrid_transport.output_dir import resolve_output_dir
from hybrid_transport.sim.object_catalog import CatalogError, ObjectSpec, load_catalog, parse_object
from hybrid_transport.sim.object_family import MEMBERS

if TYPE_CHECKING:
    from hybrid_transport.kinematics.safety_filter import SafetyFilterConfig
    from hybrid_transport.sim.object_family import FamilySettings
    from hybrid_transport.task.rewards import RewardParameters

SEEN_SHAPES = ("bar", "cylinder", "board")
#: what the privileged information describes (``objects.privileged``)
PRIVILEGED_MODES = ("one_hot", "descriptor")


#: field metadata of an allowed range, ``_range(lo, hi, lo_open=False)`` (see scenario_schema.bounded)
_range = bounded


@dataclass(frozen=True)
class ObjectsSection:
    """Which objects episodes sample from, and the privileged one-hot vocabulary."""

    names: tuple[str, ...] = SEEN_SHAPES
    #: shapes of the privileged one-hot (the training shapes); an object outside it gets an all-zero one-hot
    one_hot_shapes: tuple[str, ...] = SEEN_SHAPES
    #: inline catalog entries, same format as ``models/objects.toml`` tables; an entry named like a catalog
    #: object replaces it only with ``override = true`` in the entry
    inline: dict = field(default_factory=dict)
    #: another catalog file (default: the shipped models/objects.toml); a relative path is taken from the scenario
    #: file's folder
    catalog: str = field(default="", metadata=file_path())
    #: what the privileged information p describes: the paper's shape one-hot with mass, friction and extents
    #: (``one_hot``), or the object's geometry in each robot's own frame (``descriptor``,
    #: :mod:`hybrid_transport.task.observations`)
    privileged: str = field(default="one_hot", metadata=one_of(*PRIVILEGED_MODES))


@dataclass(frozen=True)
class FamilySection:
    """The procedural training family (:mod:`hybrid_transport.sim.object_family`).

    A share ``share`` of the episodes draws its object from the family's pool instead of ``objects.names``. The
    pool (``pool_size`` instances) is drawn from ``seed`` when an environment is built; each episode picks one
    with its environment's generator. No instance resembles an object of ``exclude`` (default: every catalog
    object of the ``unseen`` and ``real`` splits) within ``margin``.
    """

    share: float = field(default=0.0, metadata=_range(0.0, 1.0))
    #: relative weight of each member, ``{bar = 2.0, t_shape = 0.0}``; members left out weigh 1
    weights: dict = field(default_factory=dict)
    #: parameter ranges replacing the defaults, ``{round_bar = {radius = [0.02, 0.03]}}``
    ranges: dict = field(default_factory=dict)
    #: share of the mass in a point ballast, and its place along x in units of the main half length
    ballast: tuple[float, float] = field(default=(0.0, 0.3), metadata=_range(0.0, 0.9))
    ballast_x: tuple[float, float] = field(default=(-0.8, 0.8), metadata=_range(-1.0, 1.0))
    margin: float = field(default=1.0, metadata=_range(0.0, 100.0))
    pool_size: int = field(default=512, metadata=_range(1, 100_000))
    seed: int = field(default=0, metadata=_range(0, 2**31 - 1))
    #: objects no instance may resemble; empty: every catalog object of the unseen and real splits
    exclude: tuple[str, ...] = ()


#: allowed factors of the servo variation: 200 steps of random full-speed commands with the safety filter off
#: diverged in no environment at kp, kv, damping factors (4, 4, 4), (0.25, 0.25, 0.25), (4, 0.25, 0.25),
#: (0.25, 4, 4) and (4, 4, 0.25) (measured on the HSR-like MJCF)
_SERVO_FACTOR = _range(0.25, 4.0)


@dataclass(frozen=True)
class RandomizationSection:
    """Uniform ranges [low, high] sampled per episode (paper values by default).

    ``servo_kp``, ``servo_kv`` and ``joint_damping`` are factors on the robots' nominal servo gains and joint
    damping, drawn per servo and per joint (:mod:`hybrid_transport.deploy.servo_variation`); ``[1, 1]`` (the default)
    is no variation.
    """

    table_height: tuple[float, float] = field(default=(0.3, 0.6), metadata=_range(0.2, 0.7))
    #: kg; at most the HSR's 1.2 kg payload, all of it on one robot when the team is uneven; at least 0.05 kg, whose
    #: 0.5 N weight is already a thirtieth of one pad's squeeze (grasp_feasibility.HSR_MAX_GRIP_FORCE): lighter
    #: objects test nothing of a team carry, and near zero MuJoCo's inertia turns singular
    mass: tuple[float, float] = field(default=(0.2, 1.0), metadata=_range(0.05, 1.2))
    friction: tuple[float, float] = field(default=(0.5, 1.0), metadata=_range(0.05, 2.0))
    servo_kp: tuple[float, float] = field(default=(1.0, 1.0), metadata=_SERVO_FACTOR)
    servo_kv: tuple[float, float] = field(default=(1.0, 1.0), metadata=_SERVO_FACTOR)
    joint_damping: tuple[float, float] = field(default=(1.0, 1.0), metadata=_SERVO_FACTOR)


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
    num_envs: int = field(default=16, metadata=_range(1, MAX_ENVS))
    #: MuJoCo rollout threads; at most this machine's CPUs (default 2, or 1 on a one-CPU machine)
    threads: int = field(default_factory=lambda: min(2, cpu_count()), metadata=_range(1, 64))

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
    #: a finger reads "closed" once its joint is below this (m): fully open is 0.065 (0.06 at home), and a
    #: finger holding an object w wide sits at w / 2 - 0.002, e.g. 0.053 on the 0.11 m real-robot board
    finger_closed_below: float = field(default=0.058, metadata=_range(0.0, 0.065, lo_open=True))


@dataclass(frozen=True)
class SensorsSection:
    """The sensor models, each off by default (the observation then reads the simulator's measured state):
    ``[sensors.force]`` the fingertip force sensors, ``[sensors.motion_capture]`` the motion-capture system; their
    keys are the fields of :class:`~hybrid_transport.deploy.sensor_models.ForceSensorConfig` and
    :class:`~hybrid_transport.deploy.sensor_models.MotionCaptureConfig`."""

    force: dict = field(default_factory=dict)
    motion_capture: dict = field(default_factory=dict)


@dataclass(frozen=True)
class RewardsSection:
    """Reward weights (the paper's by default) and term parameters (see :mod:`hybrid_transport.task.rewards`)."""

    reach: float = field(default=3.0, metadata=_range(0.0, 1000.0))
    grasp: float = field(default=4.0, metadata=_range(0.0, 1000.0))
    grasp_team: float = field(default=7.5, metadata=_range(0.0, 1000.0))
    track: float = field(default=20.0, metadata=_range(0.0, 1000.0))
    ori: float = field(default=3.0, metadata=_range(0.0, 1000.0))
    #: m: r_reach = 1 - tanh(d / reach_scale)
    reach_scale: float = field(default=0.1, metadata=_range(0.0, 10.0, lo_open=True))
    #: m: r_track = 1 - tanh(d / track_scale)
    track_scale: float = field(default=0.3, metadata=_range(0.0, 10.0, lo_open=True))
    #: rad: r_ori = exp(-theta / tilt_scale)
    tilt_scale: float = field(default=0.2, metadata=_range(0.0, 3.2, lo_open=True))
    #: N: least squeeze of each pad for a grasp
    contact_force: float = field(default=1.0, metadata=_range(0.0, 100.0))
    #: least share of each pad's force that must lie along the closing axis
    squeeze_share: float = field(default=0.5, metadata=_range(0.0, 1.0))
    #: m: a grasp needs the end-effector this close to its grasp point
    grasp_radius: float = field(default=0.05, metadata=_range(0.0, 1.0, lo_open=True))
    #: control steps the object must be carried above the lift height before it counts as lifted
    lift_steps: int = field(default=3, metadata=_range(1, 1000))
    #: control steps without a team grasp, after the lift, that make a drop
    drop_steps: int = field(default=2, metadata=_range(1, 1000))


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
    #: further SafetyFilterConfig fields, those of SAFETY_FILTER_OPTIONS
    options: dict = field(default_factory=dict)


#: the SafetyFilterConfig fields ``safety_filter.options`` may set and their allowed values; the types are the
#: config's own annotations. A new option is one line.
SAFETY_FILTER_OPTIONS = {
    "twist_weight": _range(0.0, math.inf, length=6),
    "joint_weight": _range(0.0, math.inf, lo_open=True, length=5),
    "max_acceleration": _range(0.0, math.inf, lo_open=True, length=5),
    "position_gain": _range(0.0, 1.0, lo_open=True),
    "position_margin": _range(0.0, 0.2),
    #: "compiled" (numba kernels, the default) or "numpy" (the reference array path)
    "backend": one_of(*BACKENDS),
}


@dataclass(frozen=True)
class CommandFiltersSection:
    enabled: bool = False
    #: the chain's configuration (see hybrid_transport.deploy.command_filters.CONFIG_SCHEMA); dt is the control period
    chain: dict = field(default_factory=dict)
    #: stop and slow-down zones and the latched emergency stop (see hybrid_transport.deploy.safety_zones)
    zones: dict = field(default_factory=dict)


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

    def options_key(self, controller: str) -> str:
        """The key path of the options :meth:`options_of` gives ``controller`` (for error messages)."""
        if controller == self.name and controller not in self.options_for:
            return "controller.options"
        return f"controller.options_for.{controller}"


#: evaluation gives object j of a scenario the seed ``evaluation.seed + OBJECT_SEED_STRIDE * j``
OBJECT_SEED_STRIDE = 1009


@dataclass(frozen=True)
class EvaluationSection:
    trials: int = field(default=10, metadata=_range(1, MAX_TRIALS))
    seed: int = field(default=1000, metadata=_range(0, 2**31 - 1))

    def object_seed(self, index: int) -> int:
        """The episode seed of the scenario's object ``index`` (its place in ``objects.names``):
        ``seed + OBJECT_SEED_STRIDE * index``, so that each object has its own paired episodes."""
        return self.seed + OBJECT_SEED_STRIDE * index


@dataclass(frozen=True)
class OutputSection:
    #: where the results are written: an output, so a relative path is taken from the working directory (not from
    #: the scenario file's folder, as the files a scenario reads are) and must stay inside it; a path elsewhere
    #: must be absolute
    results_dir: str = "results"
    video: bool = False
    video_episodes: int = field(default=1, metadata=_range(0, 100))


@dataclass(frozen=True)
class Scenario:
    """A validated scenario; build one with :func:`load_scenario` or :func:`parse_scenario`."""

    name: str = "unnamed"
    description: str = ""
    objects: ObjectsSection = field(default_factory=ObjectsSection)
    family: FamilySection = field(default_factory=FamilySection)
    randomization: RandomizationSection = field(default_factory=RandomizationSection)
    task: TaskSection = field(default_factory=TaskSection)
    sim: SimSection = field(default_factory=SimSection)
    robots: RobotsSection = field(default_factory=RobotsSection)
    observation: ObservationSection = field(default_factory=ObservationSection)
    sensors: SensorsSection = field(default_factory=SensorsSection)
    rewards: RewardsSection = field(default_factory=RewardsSection)
    safety_filter: SafetyFilterSection = field(default_factory=SafetyFilterSection)
    command_filters: CommandFiltersSection = field(default_factory=CommandFiltersSection)
    controller: ControllerSection = field(default_factory=ControllerSection)
    evaluation: EvaluationSection = field(default_factory=EvaluationSection)
    output: OutputSection = field(default_factory=OutputSection)
    #: resolved catalog (shipped catalog plus inline objects); filled in by parse_scenario
    catalog: dict = field(default_factory=dict, compare=False, repr=False)
    source: str = ""
    #: the folder the file's relative paths are taken from: the scenario file's (:func:`load_scenario`), or the
    #: working directory for a scenario not read from a file
    folder: Path = field(default_factory=Path.cwd, compare=False, repr=False)

    @property
    def episode_steps(self) -> int:
        return int(round(self.task.episode_seconds / self.sim.control_period))

    def object_specs(self) -> dict[str, ObjectSpec]:
        return {name: self.catalog[name] for name in self.objects.names}

    def family_settings(self) -> FamilySettings:
        """The object family's settings (``[family]``, with the feasibility box of ``[randomization]``)."""
        from hybrid_transport.sim.object_family import FamilySettings

        section = self.family
        weights = {name: 1.0 for name in MEMBERS}
        weights.update(section.weights)
        ranges = tuple((member, tuple((key, tuple(bounds)) for key, bounds in table.items()))
                       for member, table in section.ranges.items())
        return FamilySettings(weights=tuple(weights.items()), ranges=ranges, ballast=section.ballast,
                              ballast_x=section.ballast_x, margin=section.margin, pool_size=section.pool_size,
                              mass_range=self.randomization.mass, friction_range=self.randomization.friction)

    def family_exclusions(self) -> dict[str, ObjectSpec]:
        """The objects no family instance may resemble (``family.exclude``, module doc of FamilySection)."""
        names = self.family.exclude or tuple(name for name, spec in self.catalog.items()
                                             if spec.split in ("unseen", "real"))
        return {name: self.catalog[name] for name in names}

    def reward_parameters(self) -> RewardParameters:
        """The reward's weights and parameters; the lift height is the task's."""
        from hybrid_transport.task.rewards import REWARD_WEIGHTS, RewardParameters

        section = self.rewards
        return RewardParameters(
            weights=tuple((name, getattr(section, name)) for name in REWARD_WEIGHTS),
            reach_scale=section.reach_scale, track_scale=section.track_scale, tilt_scale=section.tilt_scale,
            contact_force=section.contact_force, squeeze_share=section.squeeze_share,
            grasp_radius=section.grasp_radius, lift_height=self.task.lift_height,
            lift_steps=section.lift_steps, drop_steps=section.drop_steps,
        )

    def safety_filter_config(self) -> SafetyFilterConfig:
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

    def sensor_settings(self) -> SensorSettings:
        """The checked sensor models of ``[sensors]``."""
        return parse_sensors(self.sensors.force, self.sensors.motion_capture, self.sim.timestep)

    def replace(self, **sections: Any) -> Scenario:
        """A copy with some sections (or top-level fields) replaced, e.g. ``replace(sim=...)``."""
        return dataclasses.replace(self, **sections)


_SECTIONS = {
    "objects": ObjectsSection,
    "family": FamilySection,
    "randomization": RandomizationSection,
    "task": TaskSection,
    "sim": SimSection,
    "robots": RobotsSection,
    "observation": ObservationSection,
    "sensors": SensorsSection,
    "rewards": RewardsSection,
    "safety_filter": SafetyFilterSection,
    "command_filters": CommandFiltersSection,
    "controller": ControllerSection,
    "evaluation": EvaluationSection,
    "output": OutputSection,
}
_TOP_LEVEL = {"name": str, "description": str}
SAFETY_SOLVERS = SOLVERS


def parse_scenario(document: dict[str, Any], source: str = "<memory>", folder: Path | None = None) -> Scenario:
    """Validate a parsed TOML document into a :class:`Scenario` (nothing runs on failure); its relative file
    paths are taken from ``folder`` (default: the working directory)."""
    folder = Path.cwd() if folder is None else Path(folder).absolute()
    unknown = sorted(set(document) - set(_SECTIONS) - set(_TOP_LEVEL))
    if unknown:
        allowed = ", ".join(sorted(set(_SECTIONS) | set(_TOP_LEVEL)))
        raise ScenarioError(f"unknown scenario key '{unknown[0]}'; allowed at the top level: {allowed}")
    values: dict[str, Any] = {}
    for name, kind in _TOP_LEVEL.items():
        if name in document:
            values[name] = convert(document[name], kind, name)
    if "name" in values:
        check_name(values["name"], "scenario key 'name'", ScenarioError)
    for name, cls in _SECTIONS.items():
        if name in document:
            values[name] = cls(**resolve_file_paths(cls, check_table(cls, document[name], name), folder, name))
    scenario = Scenario(**values, source=source, folder=folder)
    return _resolve(scenario)


def _resolve(scenario: Scenario) -> Scenario:
    """Cross-field checks and the object catalog (shipped plus inline entries)."""
    if scenario.objects.catalog and not Path(scenario.objects.catalog).is_file():
        raise ScenarioError(
            f"scenario key 'objects.catalog' = {scenario.objects.catalog!r} is no file: allowed a catalog TOML "
            "file, or leave it out for the shipped models/objects.toml"
        )
    try:
        catalog = load_catalog(scenario.objects.catalog or None)
    except CatalogError as error:
        raise ScenarioError(f"scenario key 'objects.catalog': {error}") from error
    for name, entry in scenario.objects.inline.items():
        catalog[name] = _inline_object(name, entry, catalog)
    if not scenario.objects.names:
        raise ScenarioError("scenario key 'objects.names' must list at least one object")
    for key in ("names", "one_hot_shapes"):
        names = getattr(scenario.objects, key)
        if len(names) > MAX_OBJECTS:
            raise ScenarioError(f"scenario key 'objects.{key}' lists {len(names)} objects: allowed at most "
                                f"{MAX_OBJECTS}")
        if len(set(names)) != len(names):
            twice = next(name for name in names if names.count(name) > 1)
            raise ScenarioError(f"scenario key 'objects.{key}' names {twice!r} twice: allowed each object once "
                                "(results hold one entry per name)")
        for name in names:
            if name not in catalog:
                raise ScenarioError(
                    f"scenario key 'objects.{key}' names unknown object '{name}'; known: {', '.join(catalog)}"
                )
    scenario = dataclasses.replace(scenario, catalog=catalog)
    _check_family(scenario)
    sim = scenario.sim
    ratio = sim.control_period / sim.timestep
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ScenarioError(
            f"scenario key 'sim.control_period' = {sim.control_period} must be a whole multiple of "
            f"'sim.timestep' = {sim.timestep}"
        )
    if sim.substeps > MAX_SUBSTEPS:
        raise ScenarioError(
            f"scenario key 'sim.control_period' = {sim.control_period} is {sim.substeps} physics steps of "
            f"'sim.timestep' = {sim.timestep}: allowed at most {MAX_SUBSTEPS} per control period"
        )
    least = min_episode_steps(scenario.task, sim)
    if scenario.episode_steps < least:
        raise ScenarioError(
            f"scenario key 'task.episode_seconds' = {scenario.task.episode_seconds} is "
            f"{scenario.episode_steps} control periods of {sim.control_period} s: allowed at least {least} "
            f"({least * sim.control_period:g} s), the time to raise the object by task.lift_height = "
            f"{scenario.task.lift_height} m at the arm's top vertical speed of {VELOCITY_SCALE[2]:g} m/s"
        )
    _check_machine(sim)
    scenario.sensor_settings()
    if scenario.safety_filter.solver not in SAFETY_SOLVERS:
        raise ScenarioError(
            f"scenario key 'safety_filter.solver' = {scenario.safety_filter.solver!r}; "
            f"allowed: {', '.join(SAFETY_SOLVERS)}"
        )
    from hybrid_transport.kinematics.safety_filter import SafetyFilterConfig

    check_table(
        SafetyFilterConfig, scenario.safety_filter.options, "safety_filter.options", bounds=SAFETY_FILTER_OPTIONS
    )
    try:
        scenario.safety_filter_config()
    except (TypeError, ValueError) as error:
        raise ScenarioError(f"scenario key 'safety_filter.options': {error}") from error
    _check_command_filters(scenario.command_filters.chain, sim.control_period)
    parse_zones(scenario.command_filters.zones)
    _check_goal(scenario)
    try:
        resolve_output_dir(scenario.output.results_dir, "scenario key 'output.results_dir'")
    except InputError as error:
        raise ScenarioError(str(error)) from error
    return scenario


#: the most objects ``objects.names`` (or ``one_hot_shapes``) may list: each is evaluated over its own trials, and
#: 64 objects at the paper's 100 trials are 6,400 episodes, the order of :data:`MAX_TRIALS`; the shipped lists hold 9
MAX_OBJECTS = 64
#: the most physics steps per control period: the shipped rates take 10; a hundred already make a control step
#: cost ten times the physics, and a million (1 us steps, a 1 s period) make one step take seconds, so that a
#: Ctrl-C waits for it
MAX_SUBSTEPS = 100
def min_episode_steps(task: TaskSection, sim: SimSection) -> int:
    """The fewest control steps an episode may have: those in which the arm, at its top vertical speed
    (``VELOCITY_SCALE[2]``, 0.2 m/s), raises the object by ``task.lift_height`` (5 steps of 50 ms for the default
    0.05 m), before any approach or grasp. A shorter episode is a grasp_lift failure whatever the controller does."""
    return max(1, math.ceil(task.lift_height / (float(VELOCITY_SCALE[2]) * sim.control_period) - 1e-9))


def _check_family(scenario: Scenario) -> None:
    """``[family]``: known members, parameters and exclusions, numeric weights and ranges (names the key)."""
    from hybrid_transport.sim.object_family import DEFAULT_RANGES

    section = scenario.family
    for name in section.exclude:
        if name not in scenario.catalog:
            raise ScenarioError(f"scenario key 'family.exclude' names unknown object '{name}'; known: "
                                f"{', '.join(scenario.catalog)}")
    for member, weight in section.weights.items():
        if member not in DEFAULT_RANGES:
            raise ScenarioError(f"unknown scenario key 'family.weights.{member}'; allowed: {', '.join(MEMBERS)}")
        convert(weight, float, f"family.weights.{member}")
    for member, table in section.ranges.items():
        if member not in DEFAULT_RANGES:
            raise ScenarioError(f"unknown scenario key 'family.ranges.{member}'; allowed: {', '.join(MEMBERS)}")
        if not isinstance(table, dict):
            raise ScenarioError(f"scenario key 'family.ranges.{member}' must be a table, got {table!r}")
        for key, bounds in table.items():
            if key not in DEFAULT_RANGES[member]:
                raise ScenarioError(f"unknown scenario key 'family.ranges.{member}.{key}'; allowed: "
                                    f"{', '.join(DEFAULT_RANGES[member])}")
            convert(bounds, tuple[float, float], f"family.ranges.{member}.{key}")
    try:
        scenario.family_settings()
    except ValueError as error:
        raise ScenarioError(f"scenario key 'family': {error}") from error
    if scenario.objects.privileged == "descriptor" and scenario.objects.one_hot_shapes != SEEN_SHAPES:
        raise ScenarioError("scenario key 'objects.one_hot_shapes' has no use with objects.privileged = "
                            "'descriptor' (p describes the geometry, no shape vocabulary): leave it out")


def _inline_object(name: str, entry: Any, catalog: dict[str, ObjectSpec]) -> ObjectSpec:
    """The inline object ``name``; one named like a catalog object needs ``override = true``."""
    key = f"objects.inline.{name}"
    if not isinstance(entry, dict):
        raise ScenarioError(f"scenario key '{key}' must be a table, got {entry!r}")
    entry = dict(entry)
    override = entry.pop("override", False)
    if not isinstance(override, bool):
        raise ScenarioError(f"scenario key '{key}.override' must be a boolean, got {override!r}")
    if name in catalog and not override:
        raise ScenarioError(
            f"scenario key '{key}' shadows the catalog object '{name}': allowed only with '{key}.override = true'"
        )
    if override and name not in catalog:
        raise ScenarioError(f"scenario key '{key}.override' = true, but the catalog has no object '{name}' to override")
    try:
        return parse_object(name, entry)
    except CatalogError as error:
        raise ScenarioError(f"scenario key '{key}': {error}") from error


def _check_machine(sim: SimSection) -> None:
    """Threads and parallel environments within this machine (see hybrid_transport.machine_limits)."""
    cpus = cpu_count()
    if sim.threads > cpus:
        raise ScenarioError(
            f"scenario key 'sim.threads' = {sim.threads} is more than this machine's {cpus} CPUs: allowed [1, {cpus}]"
        )
    if sim.num_envs > max_envs():
        raise ScenarioError(
            f"scenario key 'sim.num_envs' = {sim.num_envs} is more than this machine steps at a useful rate: "
            f"allowed [1, {max_envs()}] ({ENVS_PER_CPU} per CPU, {cpus} CPUs)"
        )


#: the longest command latency a chain may model (s): a robot a second behind its controller is broken
MAX_LATENCY_S = 1.0


def _check_command_filters(chain: dict, dt: float) -> None:
    """The command-filter chain, enabled or not: its own checks, a delay plus jitter of at most MAX_LATENCY_S and a
    deadband below the velocity limit of each component (the saturation's, else the actuators')."""
    key = "command_filters.chain"
    try:
        CommandFilterChain.from_config(chain, dt=dt)
    except ValueError as error:
        raise ScenarioError(f"scenario key '{key}': {error}") from error
    latency = chain.get("latency", {})
    delay, jitter = latency.get("delay", 0.0), latency.get("jitter", 0.0)
    if delay + jitter > MAX_LATENCY_S:
        name = "delay" if jitter == 0.0 else "delay' + 'jitter"
        raise ScenarioError(
            f"scenario key '{key}.latency.{name}' = {delay + jitter:g} s: allowed [0, {MAX_LATENCY_S:g}] s "
            "(a robot a second behind its controller is broken)"
        )
    if "deadband" not in chain:
        return
    components = list(chain.get("components", DEFAULT_COMPONENTS))
    limit = np.array([VELOCITY_SCALE[c] if c < len(VELOCITY_SCALE) else math.inf for c in components])
    if "saturation" in chain:
        saturation = chain["saturation"]
        upper = np.broadcast_to(np.asarray(saturation["max_velocity"], dtype=float), limit.shape)
        lower = np.broadcast_to(np.asarray(saturation.get("min_velocity", -upper), dtype=float), limit.shape)
        limit = np.minimum(limit, np.minimum(upper, -lower))
    raw = chain["deadband"]["deadband"]
    band = np.broadcast_to(np.asarray(raw, dtype=float), limit.shape)
    for k in np.flatnonzero(band >= limit):
        where = f"{key}.deadband.deadband" + (f"[{k}]" if isinstance(raw, list) else "")
        raise ScenarioError(
            f"scenario key '{where}' = {band[k]:g} would hold action component {components[k]} still: allowed "
            f"[0, {limit[k]:g}), below its velocity limit"
        )




def _check_goal(scenario: Scenario) -> None:
    """The goal within the robots' workspace: height the arms reach, both bases on the floor, above the table."""
    from hybrid_transport.sim.scene import FLOOR_HALF_SIZE, SceneConfig

    x, y, z = scenario.task.goal
    if not 0.0 < z <= 1.2:
        raise ScenarioError(f"scenario key 'task.goal[2]' = {z} is out of the arms' reach: allowed (0, 1.2] m")
    reach_x = FLOOR_HALF_SIZE - BASE_RADIUS - scenario.robots.standoff
    reach_y = FLOOR_HALF_SIZE - BASE_RADIUS
    if abs(x) > reach_x:
        raise ScenarioError(
            f"scenario key 'task.goal[0]' = {x} would put a robot's base off the floor: allowed [{-reach_x:g}, "
            f"{reach_x:g}] m with robots.standoff = {scenario.robots.standoff}"
        )
    if abs(y) > reach_y:
        raise ScenarioError(
            f"scenario key 'task.goal[1]' = {y} would put the robots' bases off the floor: allowed "
            f"[{-reach_y:g}, {reach_y:g}] m"
        )
    half_x, half_y = (size / 2 for size in SceneConfig.table_size)
    table_top = scenario.randomization.table_height[1]
    if abs(x) <= half_x and abs(y) <= half_y and z <= table_top:
        raise ScenarioError(
            f"scenario key 'task.goal[2]' = {z} is inside the table (top up to {table_top} m, "
            f"randomization.table_height): allowed ({table_top}, 1.2] m above the table"
        )


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file; an error's message starts with the file's path."""
    path = Path(path)
    document = read_toml(path, ScenarioError, "scenario")
    try:
        return parse_scenario(document, source=str(path), folder=path.absolute().parent)
    except ScenarioError as error:
        raise ScenarioError(f"{path}: {error}") from error


#: the sections a deployment scenario gives a training scenario (:func:`with_deployment`)
DEPLOYMENT_SECTIONS = ("command_filters", "sensors")


def without_command_filters(scenario: Scenario) -> Scenario:
    """``scenario`` with its command pipeline switched off (``--no-command-filters``): no chain, no zones, no
    emergency stop; the sensors and the safety filter stay as the file sets them."""
    return scenario.replace(command_filters=CommandFiltersSection())


def with_deployment(scenario: Scenario, deployment: Scenario) -> Scenario:
    """``scenario`` with ``deployment``'s command pipeline and sensors: its ``[command_filters]`` and ``[sensors]``
    sections replace ``scenario``'s, everything else (name, objects, rates, rewards, evaluation) stays. They are
    checked against ``scenario``'s rates as if its file held them: the chain at its control period, the sensors
    within its physics rate."""
    composed = scenario.replace(**{name: getattr(deployment, name) for name in DEPLOYMENT_SECTIONS})
    try:
        composed.sensor_settings()
        _check_command_filters(composed.command_filters.chain, composed.sim.control_period)
    except ScenarioError as error:
        raise ScenarioError(f"deployment {deployment.source or deployment.name} on scenario "
                            f"{scenario.source or scenario.name}: {error}") from error
    return composed
