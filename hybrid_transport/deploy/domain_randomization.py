"""Domain randomization for training: per-episode, per-environment draws of the command link's, the low-pass's and
the sensor models' parameters, and the servo ranges a training run uses.

Where this sits
---------------
An experiment's ``[domain_randomization]`` section (:mod:`learning.runs.experiment`) makes the environment a training
run steps (:func:`learning.dereco.stages.train`; never the evaluation's) draw, at every episode's reset and for every
environment on its own, parameters that a scenario otherwise fixes::

    theta_{k,e} ~ U[low_theta, high_theta],   independently per parameter theta, environment k and episode e

=================================  ==============================================================  ======
parameter (experiment key)         what it sets                                                    unit
=================================  ==============================================================  ======
``latency.delay``                  the command link's delay (:class:`~hybrid_transport.command_    s
                                   filters.CommandLatency`), both robots of the environment
``latency.jitter``                 the link's jitter: arrivals ``delay + u jitter``, u ~ U[0, 1)    s
``latency.drop_probability``       the share of commands the link drops                            1
``lowpass.time_constant``          the low-pass ``tau`` of every filtered component                s
``force.noise``                    the fingertip sensors' sigma (:class:`~hybrid_transport.        N
                                   sensor_models.ForceSensorModel`)
``force.bias``                     the bound of the per-episode bias, beta ~ U[-bias, bias]        N
``force.latency``                  sample to robot                                                 s
``motion_capture.position_noise``  sigma_p of each tracked position                                m
``motion_capture.orientation_      sigma_o of each tracked orientation's rotation vector           rad
noise``
``motion_capture.latency``         capture instant to robots                                       s
``servo.kp``, ``servo.kv``,        factor ranges of the servo variation: they replace the          1
``servo.damping``                  scenario's ``randomization.servo_kp``, ``servo_kv`` and
                                   ``joint_damping`` and are drawn by :mod:`hybrid_transport.
                                   servo_variation` (per servo and per joint, per episode)
=================================  ==============================================================  ======

A parameter without a range keeps the scenario's value. The bounds of each range are those of the setting it
randomizes (a sensor's noise range those of ``[sensors.force] noise``...), and a range's low must not exceed its
high. A range of a filter or sensor the training scenario lacks (a ``lowpass`` range on a chain without a low-pass,
a ``force`` range with the force sensors off) is refused naming the key (:func:`check_applies`), as is a
``delay + jitter`` that could exceed the longest latency a chain may model.

Which chain and sensors: ``deployment`` names a scenario whose ``[command_filters]`` and ``[sensors]`` the training
scenario takes (:func:`hybrid_transport.config.scenario.with_deployment`), e.g. train with ``train.toml``'s objects,
rewards and budget through ``real_robot.toml``'s link, watchdog, limits, zones and sensors; empty: the training
scenario's own.

Draws (:class:`DomainRandomizer`): one generator for the environment batch, seeded at ``env.reset(seed)`` from
``(seed, num_envs, 4)`` like the sensor models' (:mod:`hybrid_transport.task.env`). At a reset of M environments it
draws one (M, P) uniform array, rows in environment order, columns in :data:`PARAMETERS` order (only the parameters with
a range), and writes the columns into the per-row parameters of the filters and sensor models (their docstrings,
"per row") before those reset the rows. The step never looks at it: a run without the section builds no randomizer
and its environment is the one it was before this module existed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hybrid_transport.config.scenario import MAX_LATENCY_S, RandomizationSection, Scenario
from hybrid_transport.config.schema import InputError, bounded
from hybrid_transport.deploy.command_filters import CommandFilterChain, CommandLatency, LowPassFilter
from hybrid_transport.deploy.sensor_models import (
    ForceSensorConfig,
    ForceSensorModel,
    MotionCaptureConfig,
    MotionCaptureModel,
)

Range = tuple[float, float]


def _bounds_of(cls: type, name: str) -> dict[str, Any]:
    """The :func:`~hybrid_transport.config.schema.bounded` metadata of setting ``cls.name``: a range of that
    setting obeys the setting's own bounds."""
    return dict(next(f for f in dataclasses.fields(cls) if f.name == name).metadata)


@dataclass(frozen=True)
class LatencyRanges:
    """``[domain_randomization.latency]``: the command link (the chain's ``latency`` filter)."""

    delay: Range | None = field(default=None, metadata=bounded(0.0, MAX_LATENCY_S))
    jitter: Range | None = field(default=None, metadata=bounded(0.0, MAX_LATENCY_S))
    #: the chain allows [0, 1); a range may reach 0.99
    drop_probability: Range | None = field(default=None, metadata=bounded(0.0, 0.99))


@dataclass(frozen=True)
class LowpassRanges:
    """``[domain_randomization.lowpass]``: the chain's ``lowpass`` filter."""

    #: > 0 as the chain's; 10 s bounds what a velocity smoother of a 20 Hz command stream can mean
    time_constant: Range | None = field(default=None, metadata=bounded(0.0, 10.0, lo_open=True))


@dataclass(frozen=True)
class ForceRanges:
    """``[domain_randomization.force]``: the fingertip force sensors (``[sensors.force]``)."""

    noise: Range | None = field(default=None, metadata=_bounds_of(ForceSensorConfig, "noise"))
    bias: Range | None = field(default=None, metadata=_bounds_of(ForceSensorConfig, "bias"))
    latency: Range | None = field(default=None, metadata=_bounds_of(ForceSensorConfig, "latency"))


@dataclass(frozen=True)
class MotionCaptureRanges:
    """``[domain_randomization.motion_capture]``: the motion-capture system (``[sensors.motion_capture]``)."""

    position_noise: Range | None = field(default=None, metadata=_bounds_of(MotionCaptureConfig, "position_noise"))
    orientation_noise: Range | None = field(default=None,
                                            metadata=_bounds_of(MotionCaptureConfig, "orientation_noise"))
    latency: Range | None = field(default=None, metadata=_bounds_of(MotionCaptureConfig, "latency"))


#: each servo range and the scenario setting it replaces
SERVO_SETTINGS = {"kp": "servo_kp", "kv": "servo_kv", "damping": "joint_damping"}


@dataclass(frozen=True)
class ServoRanges:
    """``[domain_randomization.servo]``: factor ranges of the servo variation (they replace ``randomization.``
    ``servo_kp``, ``servo_kv`` and ``joint_damping``)."""

    kp: Range | None = field(default=None, metadata=_bounds_of(RandomizationSection, "servo_kp"))
    kv: Range | None = field(default=None, metadata=_bounds_of(RandomizationSection, "servo_kv"))
    damping: Range | None = field(default=None, metadata=_bounds_of(RandomizationSection, "joint_damping"))


#: the tables of ``[domain_randomization]`` and their keys' dataclasses
TABLES: dict[str, type] = {"latency": LatencyRanges, "lowpass": LowpassRanges, "force": ForceRanges,
                           "motion_capture": MotionCaptureRanges, "servo": ServoRanges}

#: the parameters :class:`DomainRandomizer` draws, in the order of its columns (the servo ranges are drawn by the
#: servo variation)
PARAMETERS: tuple[str, ...] = tuple(f"{table}.{f.name}" for table, cls in TABLES.items() if table != "servo"
                                    for f in dataclasses.fields(cls))


@dataclass(frozen=True)
class DomainRandomizationSettings:
    """The checked ``[domain_randomization]`` section (module docstring)."""

    #: the scenario whose [command_filters] and [sensors] the training scenario takes (in scenarios/, or absolute);
    #: "": the training scenario's own
    deployment: str = ""
    latency: LatencyRanges = LatencyRanges()
    lowpass: LowpassRanges = LowpassRanges()
    force: ForceRanges = ForceRanges()
    motion_capture: MotionCaptureRanges = MotionCaptureRanges()
    servo: ServoRanges = ServoRanges()

    def ranges(self) -> dict[str, Range]:
        """Every range given, as ``{"table.key": (low, high)}``, servo ranges included."""
        return {f"{table}.{f.name}": value for table in TABLES for f in dataclasses.fields(getattr(self, table))
                if (value := getattr(getattr(self, table), f.name)) is not None}

    def drawn(self) -> dict[str, Range]:
        """The ranges :class:`DomainRandomizer` draws from, in :data:`PARAMETERS` order."""
        ranges = self.ranges()
        return {name: ranges[name] for name in PARAMETERS if name in ranges}

    def content(self) -> dict[str, Any]:
        """Plain data for run.json and the experiment's digest: ``deployment`` and each given range as a list."""
        return {"deployment": self.deployment, **{name: list(value) for name, value in self.ranges().items()}}

    def describe(self) -> str:
        """One line: each range, e.g. ``latency.delay U[0.015, 0.06]``, and the deployment."""
        ranges = ", ".join(f"{name} U[{low:g}, {high:g}]" for name, (low, high) in self.ranges().items())
        return f"{ranges or 'no ranges'}; chain and sensors of {self.deployment or 'the training scenario'}"

    def training_randomization(self, section: RandomizationSection) -> RandomizationSection:
        """``section`` with the servo ranges given here in place of its own."""
        given = {SERVO_SETTINGS[f.name]: value for f in dataclasses.fields(self.servo)
                 if (value := getattr(self.servo, f.name)) is not None}
        return dataclasses.replace(section, **given)


def _effective_high(settings: DomainRandomizationSettings, chain: dict[str, Any], key: str) -> float:
    """The largest value of ``latency.<key>`` a row may take: its range's high, else the chain's setting."""
    value = getattr(settings.latency, key)
    return float(value[1]) if value is not None else float(chain.get("latency", {}).get(key, 0.0))


def check_applies(settings: DomainRandomizationSettings, scenario: Scenario,
                  path: str = "domain_randomization") -> None:
    """Refuse (InputError naming the key) a range of a filter or sensor ``scenario`` does not have, or a link whose
    ``delay + jitter`` could exceed :data:`~hybrid_transport.config.scenario.MAX_LATENCY_S`."""
    filters = scenario.command_filters
    chain = filters.chain if filters.enabled else {}
    sensors = scenario.sensor_settings()
    present = {"latency": "latency" in chain, "lowpass": "lowpass" in chain, "force": sensors.force.enabled,
               "motion_capture": sensors.motion_capture.enabled, "servo": True}
    what = {"latency": "'latency' filter in an enabled command-filter chain",
            "lowpass": "'lowpass' filter in an enabled command-filter chain",
            "force": "force sensors (sensors.force.enabled)",
            "motion_capture": "motion capture (sensors.motion_capture.enabled)"}
    for name, value in settings.ranges().items():
        table = name.split(".")[0]
        if not present[table]:
            raise InputError(f"'{path}.{name}' = {list(value)}: the training scenario '{scenario.name}' has no "
                             f"{what[table]} to randomize")
    longest = _effective_high(settings, chain, "delay") + _effective_high(settings, chain, "jitter")
    if longest > MAX_LATENCY_S:
        raise InputError(f"'{path}.latency': delay + jitter may reach {longest:g} s: allowed at most "
                         f"{MAX_LATENCY_S:g} s, as in a scenario's chain")


class DomainRandomizer:
    """Draws :meth:`DomainRandomizationSettings.drawn` per reset and environment into a batch's chain and sensors.

    ``values`` holds each drawn parameter's current value per environment, ``{"latency.delay": (N,), ...}``
    (NaN before the first draw).
    """

    def __init__(self, settings: DomainRandomizationSettings, scenario: Scenario, num_envs: int,
                 chain: CommandFilterChain | None, force: ForceSensorModel | None,
                 motion_capture: MotionCaptureModel | None) -> None:
        check_applies(settings, scenario)
        ranges = settings.drawn()
        self.names = tuple(ranges)
        self.low = np.array([low for low, _ in ranges.values()])
        self.high = np.array([high for _, high in ranges.values()])
        self.values = {name: np.full(num_envs, np.nan) for name in self.names}
        self._rng = np.random.default_rng(0)
        self._latency = chain.named("latency") if chain is not None else None
        self._lowpass = chain.named("lowpass") if chain is not None else None
        self._force, self._motion_capture = force, motion_capture
        if isinstance(self._latency, CommandLatency) and any(n.startswith("latency.") for n in self.names):
            link = scenario.command_filters.chain
            self._latency.reserve(_effective_high(settings, link, "delay") + _effective_high(settings, link, "jitter"))
        for model, key in ((force, "force.latency"), (motion_capture, "motion_capture.latency")):
            if model is not None and key in ranges:
                model.reserve(ranges[key][1])

    def seed(self, seed_sequence: Any) -> None:
        """Restart the draws from ``numpy.random.default_rng(seed_sequence)``."""
        self._rng = np.random.default_rng(seed_sequence)

    def draw(self, mask: np.ndarray) -> None:
        """New parameters for the environments where ``mask`` (N,) is True, written into the filters and sensors."""
        rows = np.flatnonzero(mask)
        if not self.names or not len(rows):
            return
        drawn = self._rng.uniform(self.low, self.high, (len(rows), len(self.names)))
        value = {name: drawn[:, column] for column, name in enumerate(self.names)}
        for name, column in value.items():
            self.values[name][rows] = column

        def table(name: str) -> dict[str, np.ndarray]:
            return {key.split(".")[1]: column for key, column in value.items() if key.startswith(name + ".")}

        if isinstance(self._latency, CommandLatency) and (link := table("latency")):
            self._latency.set_rows(mask, **link)
        if isinstance(self._lowpass, LowPassFilter) and (smoothing := table("lowpass")):
            self._lowpass.set_rows(mask, **smoothing)
        if self._force is not None and (force := table("force")):
            self._force.set_rows(rows, **force)
        if self._motion_capture is not None and (capture := table("motion_capture")):
            self._motion_capture.set_rows(rows, **capture)
