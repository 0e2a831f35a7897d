"""Sensor models: what the robots measure, at each sensor's own rate, between the physics and the observation.

Where this sits
---------------
::

    MuJoCo physics substeps --> samples (rate; noise, bias) --> in flight (latency) --> held --> observation

Off (the default, and in every paper scenario), the observation reads the simulator's state at the measured
instant (:mod:`hybrid_transport.task.env`) and nothing here runs. The real robot of the paper's RQ3 measured its
fingertip forces with GelSight Mini sensors at 60 Hz and the poses of both end-effectors and the object with an
OptiTrack motion-capture system at 120 Hz; those are the defaults of the two models here.

Time
----
A control step of period ``S dt`` (``dt`` the physics timestep, ``S`` the substeps) starts at the physics instant
``n_0`` (``t_0 = n_0 dt`` on MuJoCo's clock, zero at an episode's start). MuJoCo evaluates the sensors at the start
of each substep, so the step yields readings ``r(n)`` of the states at the instants ``n = n_0, ..., n_0 + S - 1``,
and the observation is formed at ``n_obs = n_0 + S``.

Sampling. A sensor of rate ``f`` takes its ``k``-th sample at the first physics instant at or after ``k / f``:
instant ``n`` is a sample instant when ``c(n) > c(n - 1)``, with ``c(n) = floor(n dt f)``. A sensor at or above the
physics rate ``1 / dt`` samples every instant; a slower one holds its last sample in between (``f = 60`` Hz with
``dt = 5`` ms samples at 0, 20, 35, 50, 70, 85, 100 ... ms: 60 samples a second, quantised to the physics step),
across control steps where ``f`` is below the control rate. Rates above the physics rate are refused at load
time, since they cannot be represented.

Corruption. Each sample ``r(n)`` becomes the measurement ``m(n) = g(r(n))`` once, when it is taken (the noise of
one sample is held with it): see :class:`ForceSensorModel` and :class:`MotionCaptureModel` for ``g``.

Latency. A sample taken at ``n`` reaches the robot ``latency`` seconds later; the observation at ``n_obs`` is the
newest sample taken at or before ``n_obs - b``, ``b = max(1, ceil(latency / dt))``: the held signal
``h(n) = m(n_s(n))``, ``n_s(n)`` the last sample instant ``<= n``, read ``b`` instants before ``n_obs``. With no
latency ``b = 1``: the newest reading of the step, the instant the simulator's own measured state is at, so a
sensor at the physics rate without noise or latency observes exactly what the model-free path does. The latency
is quantised up to whole physics steps.

Reset. An environment's reset makes one sample of the reset state its held value at every instant before the
episode (the scene at rest, as the sensor saw it before the episode started); its episode constants (the force
sensors' biases) are drawn anew.

Per environment (domain randomization, :mod:`hybrid_transport.deploy.domain_randomization`): every model holds its
noise, bias and latency as arrays over the environments, the configured value in each until ``set_rows`` changes some
(at an episode's reset, before the model's own ``reset`` of those rows); the measurement of a sample of environment
``k`` then uses ``k``'s values, with the same draws and arithmetic as one configuration. Latencies beyond the
configured one need the history sized first: ``reserve(longest)``.

Everything is batched over the environments: no Python loop runs per environment in :meth:`SampleAndHold.update`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hybrid_transport.config.schema import ScenarioError, bounded, parse_table
from hybrid_transport.sim.quaternions import quat_multiply

#: the longest sensor latency a scenario may model (s), as for the command link
MAX_SENSOR_LATENCY_S = 1.0


@dataclass(frozen=True)
class ForceSensorConfig:
    """``[sensors.force]``: the fingertip force sensors (3 axes per finger, two fingers per robot)."""

    enabled: bool = False
    #: samples per second (Hz); the paper's GelSight Mini runs at 60 Hz
    rate: float = field(default=60.0, metadata=bounded(0.0, 10000.0, lo_open=True))
    #: standard deviation of the Gaussian noise of each sample, per axis (N)
    noise: float = field(default=0.0, metadata=bounded(0.0, 10.0))
    #: each axis of each sensor is offset by a constant drawn per episode from U[-bias, bias] (N)
    bias: float = field(default=0.0, metadata=bounded(0.0, 20.0))
    #: seconds from a sample to the robot
    latency: float = field(default=0.0, metadata=bounded(0.0, MAX_SENSOR_LATENCY_S))


@dataclass(frozen=True)
class MotionCaptureConfig:
    """``[sensors.motion_capture]``: one motion-capture system tracking the object and both end-effectors."""

    enabled: bool = False
    #: capture instants per second (Hz); the paper's OptiTrack runs at 120 Hz
    rate: float = field(default=120.0, metadata=bounded(0.0, 10000.0, lo_open=True))
    #: standard deviation of the Gaussian noise of each tracked position, per axis (m)
    position_noise: float = field(default=0.0, metadata=bounded(0.0, 0.1))
    #: standard deviation of each component of the rotation vector that perturbs each tracked orientation (rad)
    orientation_noise: float = field(default=0.0, metadata=bounded(0.0, 0.5))
    #: seconds from a capture instant to the robots
    latency: float = field(default=0.0, metadata=bounded(0.0, MAX_SENSOR_LATENCY_S))


@dataclass(frozen=True)
class SensorSettings:
    """The checked ``[sensors]`` tables of a scenario."""

    force: ForceSensorConfig = ForceSensorConfig()
    motion_capture: MotionCaptureConfig = MotionCaptureConfig()


def parse_sensors(force: Any, motion_capture: Any, timestep: float, path: str = "sensors") -> SensorSettings:
    """The ``[sensors.force]`` and ``[sensors.motion_capture]`` tables, checked: known keys, numbers in range,
    and each rate at most the physics rate ``1 / timestep`` (the instants a sensor can sample)."""
    settings = SensorSettings(
        force=parse_table(ForceSensorConfig, force, f"{path}.force"),
        motion_capture=parse_table(MotionCaptureConfig, motion_capture, f"{path}.motion_capture"),
    )
    physics_rate = 1.0 / timestep
    for name in ("force", "motion_capture"):
        rate = getattr(settings, name).rate
        if rate > physics_rate * (1.0 + 1e-9):
            raise ScenarioError(
                f"scenario key '{path}.{name}.rate' = {rate:g} Hz is above the physics rate: allowed "
                f"(0, {physics_rate:g}] Hz (1 / sim.timestep, the instants a sensor can sample)"
            )
    return settings


def _lag(latency: Any, timestep: float) -> np.ndarray:
    """``b = max(1, ceil(latency / dt))`` physics instants (module docstring), elementwise."""
    latency = np.asarray(latency, dtype=np.float64)
    if not np.isfinite(latency).all() or (latency < 0.0).any():
        raise ValueError(f"latency must be finite and >= 0, got {latency!r}")
    return np.maximum(1, np.ceil(latency / timestep - 1e-9)).astype(np.int64)


def _row_noise(value: Any, name: str) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if not np.isfinite(array).all() or (array < 0.0).any():
        raise ValueError(f"{name} must be finite and >= 0 in every row, got {value!r}")
    return array


class SampleAndHold:
    """The timing of a batch of sensors of one rate and latency: sampling, latency and hold (module docstring).

    ``num_envs`` environments, ``width`` numbers per environment (all of one rate and latency, e.g. both robots'
    fingertip forces). ``value`` (num_envs, width) is what the robots observe after the last :meth:`update` or
    :meth:`reset`. The history keeps the held signal of the last ``L`` instants, ``L`` the largest lag it has room
    for; environment ``k`` observes the one ``lag[k]`` instants before the observation.
    """

    def __init__(self, num_envs: int, width: int, rate: float, latency: float, timestep: float) -> None:
        if not (rate > 0.0 and timestep > 0.0 and latency >= 0.0):
            raise ValueError(f"need rate > 0, timestep > 0 and latency >= 0, got {rate}, {timestep}, {latency}")
        self.timestep = timestep
        #: samples per physics step, f dt (at most 1 for a representable rate)
        self.samples_per_step = rate * timestep
        #: b per environment: the observation reads the held signal this many physics instants before it is formed
        self.lag = np.full(num_envs, _lag(latency, timestep))
        self._rows = np.arange(num_envs)
        self._history = np.zeros((num_envs, int(_lag(latency, timestep)), width))
        self.value = np.zeros((num_envs, width))

    def reserve(self, longest: float) -> None:
        """Room for latencies up to ``longest`` seconds (:meth:`set_latency`); the held values are reset to zero."""
        capacity = max(self._history.shape[1], int(_lag(longest, self.timestep)))
        self._history = np.zeros((len(self._rows), capacity, self._history.shape[2]))
        self.value = np.zeros_like(self.value)

    def set_latency(self, rows: np.ndarray, latency: Any) -> None:
        """Environments ``rows`` (indices) observe with ``latency`` (s, one per row) from their next :meth:`reset`."""
        lags = _lag(latency, self.timestep)
        if (lags > self._history.shape[1]).any():
            longest = self._history.shape[1] * self.timestep
            raise ValueError(f"latency {latency!r} s exceeds the {longest:g} s the history holds; reserve() first")
        self.lag[rows] = lags

    def sample_instants(self, first: np.ndarray, substeps: int) -> np.ndarray:
        """(N, S) bool: which of the instants ``first[k] + j``, ``j < substeps``, are sample instants."""
        instants = np.asarray(first, dtype=np.int64)[:, None] + np.arange(-1, substeps)
        count = np.floor(instants * self.samples_per_step + 1e-9)
        return count[:, 1:] > count[:, :-1]

    def reset(self, rows: np.ndarray, measurement: np.ndarray) -> None:
        """Environments ``rows`` (indices or a boolean mask) held ``measurement`` (M, width) at every instant."""
        self._history[rows] = measurement[:, None, :]
        self.value[rows] = measurement

    def update(
        self, first: np.ndarray, readings: np.ndarray, measure: Callable[[np.ndarray, np.ndarray], np.ndarray]
    ) -> None:
        """One control step: ``readings`` (N, S, width) at the instants ``first[k] + j``; ``measure(samples, env)``
        turns the readings taken, (M, width) of environments ``env`` (M,), into measurements (M, width)."""
        n, substeps, _ = readings.shape
        taken = self.sample_instants(first, substeps)
        measurements = measure(readings[taken], np.nonzero(taken)[0])  # m(n) of the samples, in row-major order
        # h(n) is needed at the last min(lag, S) instants of the step only: the latest sample of the row up to n
        # (its ordinal among all samples), or the held value from before the step where the row took none yet
        capacity = self._history.shape[1]
        needed = min(capacity, substeps)
        ordinal = (np.cumsum(taken, axis=None).reshape(n, substeps) - 1)[:, -needed:]
        any_yet = np.cumsum(taken, axis=1)[:, -needed:] > 0
        held = np.broadcast_to(self._history[:, -1:, :], (n, needed, self._history.shape[-1]))
        if len(measurements):
            held = np.where(any_yet[..., None], measurements[np.maximum(ordinal, 0)], held)
        self._history = np.concatenate([self._history, held], axis=1)[:, -capacity:]
        self.value = self._history[self._rows, capacity - self.lag]


class ForceSensorModel:
    """Both robots' fingertip force sensors: 2 robots x 2 fingers x 3 axes, (N, 2, 6) like the true force.

    Measurement of a sample (per axis): ``m = f + beta + sigma eps``, ``eps ~ N(0, 1)`` drawn per sample and
    ``beta ~ U[-bias, bias]`` drawn per episode for each axis of each sensor, ``sigma`` = ``noise``. The observation's
    ternary signal is computed from consecutive observed values, where a constant bias cancels; it matters to
    anything that reads the force itself, and the noise and the hold matter to the signal. ``noise``, ``bias`` and
    ``latency`` may differ per environment (:meth:`set_rows`): ``sigma_k`` and ``bias_k`` of the sample's environment.
    """

    width = 12

    def __init__(self, config: ForceSensorConfig, num_envs: int, timestep: float) -> None:
        self.config = config
        self.timing = SampleAndHold(num_envs, self.width, config.rate, config.latency, timestep)
        #: each environment's offsets beta (N, 12), drawn at its reset
        self.bias = np.zeros((num_envs, self.width))
        #: each environment's sigma (N,) and bias bound (N,): the configured ones unless set_rows changed them
        self.noise = np.full(num_envs, config.noise)
        self.bias_range = np.full(num_envs, config.bias)
        self._rng = np.random.default_rng(0)

    def reserve(self, longest: float) -> None:
        """Room for latencies up to ``longest`` seconds (see :meth:`SampleAndHold.reserve`)."""
        self.timing.reserve(longest)

    def set_rows(self, rows: np.ndarray, *, noise: Any = None, bias: Any = None, latency: Any = None) -> None:
        """Environments ``rows`` (indices) take these values (one per row) from their next :meth:`reset` on; the
        ones left out keep theirs."""
        if noise is not None:
            self.noise[rows] = _row_noise(noise, "noise")
        if bias is not None:
            self.bias_range[rows] = _row_noise(bias, "bias")
        if latency is not None:
            self.timing.set_latency(rows, latency)

    def seed(self, seed_sequence: Any) -> None:
        """Restart the noise and bias draws from ``numpy.random.default_rng(seed_sequence)``."""
        self._rng = np.random.default_rng(seed_sequence)

    @property
    def value(self) -> np.ndarray:
        """(N, 2, 6): the force each robot observes, left finger then right, in the fingertip frames (N)."""
        return self.timing.value.reshape(-1, 2, 6)

    def _measure(self, force: np.ndarray, env: np.ndarray) -> np.ndarray:
        measured = force + self.bias[env]
        sigma = self.noise[env]
        if (sigma > 0.0).any():
            measured = measured + sigma[:, None] * self._rng.standard_normal(force.shape)
        return measured

    def reset(self, rows: np.ndarray, force: np.ndarray) -> None:
        """New episodes in ``rows`` (indices): new biases, and the reset state's force (M, 2, 6) held."""
        rows = np.asarray(rows)
        bound = self.bias_range[rows][:, None]
        if (bound > 0.0).any():
            self.bias[rows] = self._rng.uniform(-bound, bound, (len(rows), self.width))
        else:
            self.bias[rows] = 0.0
        self.timing.reset(rows, self._measure(force.reshape(len(rows), self.width), rows))

    def update(self, first: np.ndarray, force: np.ndarray) -> None:
        """One control step of true forces (N, S, 2, 6) at the instants ``first[k] + j``."""
        n, substeps = force.shape[:2]
        self.timing.update(first, force.reshape(n, substeps, self.width), self._measure)


#: the bodies the motion-capture system tracks, in the order of its reading
TRACKED = ("object", "ee0", "ee1")


def perturb_orientation(quat: np.ndarray, rotation_vector: np.ndarray) -> np.ndarray:
    """``q (x) exp(omega / 2)``: unit quaternions (..., 4) turned by the rotation vectors ``omega`` (..., 3), in
    their own (body) frame; the angle between the two is ``|omega|``."""
    angle = np.linalg.norm(rotation_vector, axis=-1, keepdims=True)
    axis = np.divide(rotation_vector, angle, out=np.zeros_like(rotation_vector), where=angle > 0.0)
    turn = np.concatenate([np.cos(angle / 2.0), np.sin(angle / 2.0) * axis], axis=-1)
    return quat_multiply(quat, turn)


class MotionCaptureModel:
    """One motion-capture system shared by both robots: at each capture instant one reading of the poses of the
    object and of both end-effectors (world frame), which every robot then observes.

    Measurement of a sample, per tracked body: position ``p + sigma_p eps``, ``eps ~ N(0, I_3)``; orientation
    ``q (x) exp(omega / 2)``, ``omega ~ N(0, sigma_o^2 I_3)`` (:func:`perturb_orientation`), so the orientation
    error is an angle ``|omega|`` with ``E |omega|^2 = 3 sigma_o^2``. Both robots observe the same object reading,
    each its own end-effector's reading of the same instant. ``sigma_p``, ``sigma_o`` and the latency may differ per
    environment (:meth:`set_rows`).
    """

    width = 7 * len(TRACKED)

    def __init__(self, config: MotionCaptureConfig, num_envs: int, timestep: float) -> None:
        self.config = config
        self.timing = SampleAndHold(num_envs, self.width, config.rate, config.latency, timestep)
        #: each environment's sigma_p and sigma_o (N,): the configured ones unless set_rows changed them
        self.position_noise = np.full(num_envs, config.position_noise)
        self.orientation_noise = np.full(num_envs, config.orientation_noise)
        self._rng = np.random.default_rng(0)

    def reserve(self, longest: float) -> None:
        """Room for latencies up to ``longest`` seconds (see :meth:`SampleAndHold.reserve`)."""
        self.timing.reserve(longest)

    def set_rows(self, rows: np.ndarray, *, position_noise: Any = None, orientation_noise: Any = None,
                 latency: Any = None) -> None:
        """Environments ``rows`` (indices) take these values (one per row) from their next :meth:`reset` on; the
        ones left out keep theirs."""
        if position_noise is not None:
            self.position_noise[rows] = _row_noise(position_noise, "position_noise")
        if orientation_noise is not None:
            self.orientation_noise[rows] = _row_noise(orientation_noise, "orientation_noise")
        if latency is not None:
            self.timing.set_latency(rows, latency)

    def seed(self, seed_sequence: Any) -> None:
        """Restart the noise draws from ``numpy.random.default_rng(seed_sequence)``."""
        self._rng = np.random.default_rng(seed_sequence)

    @staticmethod
    def reading(obj_pos, obj_quat, ee_pos, ee_quat) -> np.ndarray:
        """The poses (object (..., 3) and (..., 4); end-effectors (..., 2, 3) and (..., 2, 4)) as one reading
        (..., 21): position then quaternion of each body of :data:`TRACKED`."""
        object_pose = np.concatenate([obj_pos, obj_quat], axis=-1)[..., None, :]
        ee_pose = np.concatenate([ee_pos, ee_quat], axis=-1)
        return np.concatenate([object_pose, ee_pose], axis=-2).reshape(*obj_pos.shape[:-1], -1)

    def poses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The observed reading: object position (N, 3) and unit quaternion (N, 4), end-effector positions
        (N, 2, 3) and unit quaternions (N, 2, 4)."""
        bodies = self.timing.value.reshape(-1, len(TRACKED), 7)
        quat = bodies[..., 3:] / np.linalg.norm(bodies[..., 3:], axis=-1, keepdims=True)
        return bodies[:, 0, :3], quat[:, 0], bodies[:, 1:, :3], quat[:, 1:]

    def _measure(self, reading: np.ndarray, env: np.ndarray) -> np.ndarray:
        bodies = reading.reshape(-1, len(TRACKED), 7).copy()
        sigma_p, sigma_o = self.position_noise[env][:, None, None], self.orientation_noise[env][:, None, None]
        if (sigma_p > 0.0).any():
            bodies[..., :3] += sigma_p * self._rng.standard_normal(bodies[..., :3].shape)
        if (sigma_o > 0.0).any():
            omega = sigma_o * self._rng.standard_normal(bodies[..., :3].shape)
            bodies[..., 3:] = perturb_orientation(bodies[..., 3:], omega)
        return bodies.reshape(reading.shape)

    def reset(self, rows: np.ndarray, reading: np.ndarray) -> None:
        """New episodes in ``rows`` (indices): one capture of the reset state's poses (M, 21) held."""
        rows = np.asarray(rows)
        self.timing.reset(rows, self._measure(reading, rows))

    def update(self, first: np.ndarray, reading: np.ndarray) -> None:
        """One control step of true poses (N, S, 21) at the instants ``first[k] + j``."""
        self.timing.update(first, reading, self._measure)


def build_sensor_models(
    settings: SensorSettings, num_envs: int, timestep: float
) -> tuple[ForceSensorModel | None, MotionCaptureModel | None]:
    """The enabled models of ``settings`` (None for a disabled one)."""
    force = ForceSensorModel(settings.force, num_envs, timestep) if settings.force.enabled else None
    capture = settings.motion_capture
    motion_capture = MotionCaptureModel(capture, num_envs, timestep) if capture.enabled else None
    return force, motion_capture

