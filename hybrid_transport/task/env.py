"""The cooperative transport task as a batched, seeded Dec-POMDP environment.

``TransportEnv`` runs N episodes in lock step (N from the scenario). One control step:

1. actions (N, 2, 6) in [-1, 1]; a row with a non-finite entry is refused for that environment
   only: its robots get a safe stop (the safety filter's braking command, within the acceleration
   limit; gripper command held), counted in ``info["invalid_actions"]``; the other environments
   are untouched;
2. the base/arm part is scaled to velocity references (base 0.22 m/s, arm_lift 0.2 m/s, arm_flex
   1.2 rad/s, wrist_flex 1.5 rad/s), goes through the command filters (when the scenario enables
   them), the stop and slow-down zones and the latched emergency stop (when the scenario enables the
   filters and configures ``command_filters.zones``, :mod:`hybrid_transport.deploy.safety_zones`; reported
   in ``info["zone"]``, ``info["estop"]`` and ``info["estop_reason"]``, a code of
   :data:`~hybrid_transport.deploy.safety_zones.ESTOP_REASONS`) and then the safety-filter
   QP (all robots of all environments in one batched call),
   which returns the joint velocities for the actuators; the gripper torque bypasses both. The
   table half-space keeps the finger pads and the palm ``safety_filter.table_clearance`` above
   each episode's table top. ``info`` carries the filter's input (``filter_reference``, float64, (N, 2, 5):
   the reference after the command filters and zones, NaN where the action was invalid), the command applied
   (``applied_command``, (N, 2, 5)), the previous command the filter will use at the next step (``previous_command``:
   the applied one, or the new episode's where an episode was reset), the filter's per-robot
   rung (``filter_status``, :class:`~hybrid_transport.kinematics.safety_filter.FilterStatus`),
   where the chain's watchdog is stopping a robot whose commands stopped arriving (``watchdog_stop``,
   (N, 2); the chain's closed-loop feedback is the applied command of the previous step)
   and, at episode ends, the per-episode count of each fallback rung (``episode_filter_rungs``,
   (N, 4): softened, acceleration relaxed, braked, invalid input);
3. physics for ``control_period / timestep`` substeps through ``mujoco.rollout`` (C++ threads,
   one ``MjModel`` per environment so that every episode has its own shape, mass, friction and
   table height, see :mod:`hybrid_transport.sim.scene`);
4. the sensor models, where the scenario enables them, sample the substeps' readings
   (:mod:`hybrid_transport.deploy.sensor_models`);
5. observations, privileged information (per robot, (N, 2, P): the shape one-hot, mass, friction and
   bounding-box extents, the same vector in both robots' rows), rewards (:mod:`hybrid_transport.task.observations`,
   :mod:`hybrid_transport.task.rewards`), episode bookkeeping and automatic reset; ``info["hand_probes_object"]``
   (N, 2) marks a robot whose hand closes or touches where the training objects differ
   (:mod:`hybrid_transport.task.informative_contact`), ``info["hand_in_object_frame"]`` (N, 2, 3) is each
   end-effector in the object's frame and ``info["hand_squeezes"]`` (N, 2) a robot whose pads squeeze
   something, wherever it holds it (:func:`hybrid_transport.task.rewards.squeezing`; the reward's grasp also asks
   for the catalog's grasp point), for :mod:`hybrid_transport.probes.grasp`.

Observations are read at the *measured state*: the state at the start of the last physics
substep, which is the state MuJoCo evaluated the step's sensors at (fingertip forces, the
end-effector's world pose). They are therefore one physics step (5 ms by default) old, like a
real sensor's reading, and consistent with each other. The end-effector pose comes from
``framepos``/``framequat`` sensors, so no per-environment Python runs to read it.

Sensor models (``[sensors]``, off by default): with ``sensors.force`` the ternary force signal is computed
from the fingertip force sensors' sampled, noisy, biased and held readings; with ``sensors.motion_capture``
the object pose and both end-effector poses the observation uses (goal vector, object pose in the
end-effector frame) are one motion-capture reading shared by both robots. The arm joints and the finger
bits stay the encoders' exact values. Rewards, outcomes, the zones and the object knowledge given to an
object-aware controller keep reading the simulator's state. Servo variation (``randomization.servo_kp``,
``servo_kv``, ``joint_damping``, off by default) writes each episode's servo gains and joint damping into its
environment's model at the reset (:mod:`hybrid_transport.deploy.servo_variation`), from per-environment generators
apart from the episodes' (turning it on changes no episode's object, mass, friction or table height).

Domain randomization (``domain_randomization=``, training only, off by default): a
:class:`~hybrid_transport.deploy.domain_randomization.DomainRandomizationSettings` makes every reset draw each
environment's link, low-pass and sensor parameters anew (:mod:`hybrid_transport.deploy.domain_randomization`), from a
generator of its own, and its servo ranges replace the scenario's. Without it no randomizer exists and nothing
changes.

An environment whose physics diverges (non-finite state, exploding velocity, or MuJoCo's own
reset after a bad acceleration, seen as a jump of the simulation clock) ends its episode with
``info["diverged"]`` set; the rest of the batch is unaffected. The same seed gives bit-identical
observations and rewards: every environment draws its episodes from its own generator, seeded
from ``(seed, env index)``.

Objects: each episode draws one of the scenario's ``objects.names``, or, with a ``[family]`` section, in a share
``family.share`` of the episodes an instance of the procedural family (:mod:`hybrid_transport.sim.object_family`)
from a pool drawn once from ``family.seed``. The reward's grasp points, the outcome's rest height, the oracle's
knowledge and the privileged information all come from the episode's own object (:meth:`Scene.object_spec`), never
from a catalog name.

Start states for training (:meth:`TransportEnv.set_start_states`): by default every episode starts
from the scene's initial state (robots at home, object at rest on the table). Given a bank of
:class:`EpisodeSnapshot` (an episode captured at some control step, e.g. along a model-based
controller's run, see :mod:`learning.dereco.expert_starts`), a fraction of the episodes instead starts
from a snapshot drawn uniformly from it: its object, mass, friction and table height, its physics
state, the previous action and command, the elapsed steps (the episode keeps its 12 s limit), whether the
object had been lifted and whether a hand had probed it (:attr:`TransportEnv.episode_probed`: a teacher
whose privileged information is revealed at contact starts such an episode with it shown, as its student, who
remembers the contact, would). Evaluation never sets a bank.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import rollout

from hybrid_transport.config.scenario import Scenario
from hybrid_transport.deploy.command_filters import CommandFilterChain
from hybrid_transport.deploy.domain_randomization import DomainRandomizationSettings, DomainRandomizer
from hybrid_transport.deploy.safety_zones import ZoneMonitor, parse_zones
from hybrid_transport.deploy.sensor_models import MotionCaptureModel, build_sensor_models
from hybrid_transport.deploy.servo_variation import ServoVariation
from hybrid_transport.kinematics.robot_model import ACT_DIM, VELOCITY_SCALE, RobotModel
from hybrid_transport.kinematics.safety_filter import FilterStatus, SafetyFilter
from hybrid_transport.sim.object_family import family_pool, shape_signature
from hybrid_transport.sim.quaternions import quat_conjugate, quat_multiply, quat_to_matrix, yaw_quat
from hybrid_transport.sim.scene import (
    EE_SITE,
    HOME_QPOS,
    EpisodeParams,
    RandomizationRanges,
    SceneConfig,
    build_scene,
    sample_episode_params,
)
from hybrid_transport.task.env_api import FINAL_CRITIC_OBS_KEY, FINAL_STATE_KEY, EnvOutput, ObjectKnowledge
from hybrid_transport.task.informative_contact import hand_probes_object, in_object_frame, information_box
from hybrid_transport.task.observations import (
    DESCRIPTOR_DIM,
    OBS_DIM,
    object_descriptor,
    relative_pose,
    ternary_force,
    yaw_rotate_into,
)
from hybrid_transport.task.rewards import OUTCOME_CODE, OutcomeTracker, compute_rewards, squeezing

#: the task's agents: the scene's two robots (:data:`~hybrid_transport.sim.scene.ROBOT_PREFIXES`)
NUM_AGENTS = 2
#: the fallback rungs an episode counts (invalid input: INVALID_REFERENCE and INVALID_STATE together)
FALLBACK_RUNGS = np.array(
    [FilterStatus.SOFTENED, FilterStatus.ACCELERATION_RELAXED, FilterStatus.BRAKED, FilterStatus.INVALID_REFERENCE]
)
MAX_JOINT_SPEED = 50.0  # |qvel| beyond this (m/s or rad/s) means the simulation diverged
#: the random streams apart from the episodes' ([seed, env index]): servo factors [seed, env index, 1], the
#: force sensors', the motion capture's and the domain randomization's draws [seed, num_envs, 2], [seed, num_envs, 3]
#: and [seed, num_envs, 4]
_SERVO_STREAM, _FORCE_STREAM, _MOTION_CAPTURE_STREAM, _DOMAIN_STREAM = 1, 2, 3, 4
_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


@dataclass(frozen=True)
class EpisodeSnapshot:
    """One environment's episode at one control step: what another episode needs to start there.

    ``state`` and ``measured`` are MuJoCo full-physics state vectors (now, and the state the sensors saw),
    ``sensors`` the sensor data; ``prev_action`` (2, 6), ``prev_force`` (2, 6) and ``prev_command`` (2, 5)
    the per-robot memories the observations and the safety filter keep; ``steps`` the control steps elapsed;
    ``probed`` whether either hand had probed the object by then (:attr:`TransportEnv.episode_probed`).
    """

    params: EpisodeParams
    state: np.ndarray
    measured: np.ndarray
    sensors: np.ndarray
    prev_action: np.ndarray
    prev_force: np.ndarray
    prev_command: np.ndarray
    steps: int
    lifted: bool
    dropped: bool
    probed: bool = False


def _norm(vectors: np.ndarray, axis: int, keepdims: bool = False) -> np.ndarray:
    """Euclidean norms along ``axis``, ``sqrt(sum x^2)``: ``np.linalg.norm``'s own arithmetic for real arrays (the
    same sum, bit for bit), without its argument handling, a sizeable part of its time on arrays of 32 to 64 rows."""
    return np.sqrt(np.add.reduce(vectors * vectors, axis=axis, keepdims=keepdims))


def _zero_nonfinite(values: np.ndarray) -> np.ndarray:
    """``np.nan_to_num(values)`` (NaN to 0, infinities to the largest floats), without its copy and masks when
    every value is finite (the rule: only a diverged environment has any, and it is reset right after)."""
    return values if np.isfinite(values).all() else np.nan_to_num(values)


class TransportEnv:
    """N parallel two-robot transport episodes; see the module docstring for one step."""

    num_agents = NUM_AGENTS
    obs_dim = OBS_DIM
    act_dim = ACT_DIM

    def __init__(self, scenario: Scenario, *, safety_filter: bool | None = None, num_envs: int | None = None,
                 domain_randomization: DomainRandomizationSettings | None = None) -> None:
        self.scenario = scenario
        self.num_envs = num_envs if num_envs is not None else scenario.sim.num_envs
        if self.num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {self.num_envs}")
        sim = scenario.sim
        self.substeps = sim.substeps
        self.control_period = sim.control_period
        self.episode_steps = scenario.episode_steps
        self.scene = build_scene(
            SceneConfig(
                objects=tuple(dict.fromkeys(scenario.objects.names)),
                robot_standoff=scenario.robots.standoff,
                goal=scenario.task.goal,
                timestep=sim.timestep,
                family_slots=scenario.family.share > 0.0,
            ),
            catalog=scenario.catalog,
        )
        #: the procedural family's instances episodes draw from (empty without ``[family]``)
        self.family_pool = (family_pool(scenario.family_settings(), scenario.family_exclusions(), scenario.family.seed)
                            if scenario.family.share > 0.0 else ())
        self.models = [self.scene.make_model() for _ in range(self.num_envs)]
        self._scratch = mujoco.MjData(self.scene.model)
        self._thread_data = [mujoco.MjData(self.scene.model) for _ in range(sim.threads)]
        self._rollout = rollout.Rollout(nthread=sim.threads)
        model = self.scene.model
        self._nstate = mujoco.mj_stateSize(model, _STATE_SPEC)
        self._qpos_offset = 1  # state = [time, qpos, qvel, act]
        self._qvel_offset = 1 + model.nq
        self._nv = model.nv
        self._timestep = model.opt.timestep
        self._state = np.zeros((self.num_envs, self._nstate))
        self._ctrl = np.zeros((self.num_envs, model.nu))
        self._sensors = np.zeros((self.num_envs, model.nsensordata))
        self._measured = np.zeros((self.num_envs, self._nstate))
        self._rollout_control = np.zeros((self.num_envs, self.substeps, model.nu))
        self._rollout_state = np.zeros((self.num_envs, self.substeps, self._nstate))
        self._rollout_sensors = np.zeros((self.num_envs, self.substeps, model.nsensordata))

        # Kinematics: one Pinocchio model of the robot, from the same MJCF MuJoCo compiled.
        self.robot_model = RobotModel()
        self._ee_frame = self.robot_model.frame_id(EE_SITE)
        self._placement_yaw = np.array([robot.base_yaw for robot in self.scene.robots])
        self._object_turn = yaw_quat(self._placement_yaw)  # (2, 4): the object frame as each robot sees it
        self._quat_hemisphere = self._home_relative_quat()
        enabled = scenario.safety_filter.enabled if safety_filter is None else safety_filter
        self.safety_filter_enabled = enabled
        self.safety = SafetyFilter(
            self.robot_model, enabled=enabled, dt=self.control_period, config=scenario.safety_filter_config()
        )
        clearance = scenario.safety_filter.table_clearance
        self._table_clearance = clearance if clearance >= 0.0 else None
        self._prev_command = np.zeros((self.num_envs * NUM_AGENTS, 5))
        self.command_filters = (
            CommandFilterChain.from_config(scenario.command_filters.chain, dt=self.control_period)
            if scenario.command_filters.enabled
            else None
        )
        zones = parse_zones(scenario.command_filters.zones)
        self.zone_monitor = (
            ZoneMonitor(zones, self.num_envs) if scenario.command_filters.enabled and zones else None
        )

        # Privileged information p of each robot (observations module doc): shape one-hot, mass, friction,
        # bounding-box extents (both robots' rows hold the same vector), or the object descriptor in each robot's view.
        self.privileged = scenario.objects.privileged
        self.one_hot_shapes = scenario.objects.one_hot_shapes
        self.priv_dim = len(self.one_hot_shapes) + 5 if self.privileged == "one_hot" else DESCRIPTOR_DIM
        self._catalog_signatures = ({name: shape_signature(self.scene.shapes[name].spec) for name in self.scene.shapes}
                                    if self.privileged == "descriptor" else {})
        self.reward_params = scenario.reward_parameters()
        self.randomization = RandomizationRanges(
            table_height=scenario.randomization.table_height,
            mass=scenario.randomization.mass,
            friction=scenario.randomization.friction,
        )
        self.goal = np.asarray(scenario.task.goal, dtype=float)
        self._robot_qpos_adr = np.stack([robot.qpos_adr for robot in self.scene.robots])  # (2, 8)
        self._robot_q_columns = self._qpos_offset + self._robot_qpos_adr  # the same, in the state vector
        self._force_adr = np.stack(
            [np.concatenate([adr + np.arange(3) for adr in robot.force_sensor_adr]) for robot in self.scene.robots]
        )  # (2, 6)
        self._ee_pos_adr = np.stack([robot.ee_pose_sensor_adr[0] + np.arange(3) for robot in self.scene.robots])
        self._ee_quat_adr = np.stack([robot.ee_pose_sensor_adr[1] + np.arange(4) for robot in self.scene.robots])
        # per robot, its sensordata columns as _kinematics reads them in one gather: ee position, quaternion, forces
        self._robot_sensor_columns = np.concatenate([self._ee_pos_adr, self._ee_quat_adr, self._force_adr], axis=1)
        self._velocity_actuators = np.stack([robot.velocity_actuators for robot in self.scene.robots])
        # The arm servos' position targets (intvelocity activations) in the state vector: the
        # safety filter's joint position limits act on them (they integrate the command exactly).
        # Keep-out (when configured): each robot keeps its base away from its partner's, the point
        # given in its own origin frame (robot 1's is turned by pi).
        self._world_from_robot = [robot.world_from_robot() for robot in self.scene.robots]
        act_offset = 1 + model.nq + model.nv
        self._arm_target_adr = act_offset + model.actuator_actadr[self._velocity_actuators[:, 3:6]]  # (2, 3)
        self._gripper_actuators = np.array([robot.gripper_actuator for robot in self.scene.robots])
        self._obj_adr = self.scene.object_qpos_adr
        self._information_box = information_box([self.scene.shapes[name].spec for name in scenario.objects.names]
                                                + [instance.spec for instance in self.family_pool])

        n = self.num_envs
        self._rngs: list[np.random.Generator] = []
        self.episode_params: list[EpisodeParams | None] = [None] * n
        self._grasp_local = np.zeros((n, 2, 3))
        self._priv = np.zeros((n, NUM_AGENTS, self.priv_dim), dtype=np.float32)
        self._rest_height = np.zeros(n)
        self._table_height = np.zeros(n)
        self._prev_action = np.zeros((n, 2, ACT_DIM))
        self._prev_force = np.zeros((n, 2, 6))
        self._steps = np.zeros(n, dtype=np.int64)
        self._outcomes = OutcomeTracker(n, self.reward_params)
        self._episode_return = np.zeros((n, 2))
        self._episode_interventions = np.zeros(n, dtype=np.int64)
        self._episode_limit_violations = np.zeros(n, dtype=np.int64)
        self._episode_rungs = np.zeros((n, len(FALLBACK_RUNGS)), dtype=np.int64)
        self.force_sensor, self.motion_capture = build_sensor_models(
            scenario.sensor_settings(), n, sim.timestep
        )
        randomization = scenario.randomization
        if domain_randomization is not None:
            randomization = domain_randomization.training_randomization(randomization)
        variation = ServoVariation(
            self.scene, randomization.servo_kp, randomization.servo_kv, randomization.joint_damping
        )
        self.servo_variation = variation if variation.varies else None
        self._servo_rngs: list[np.random.Generator] = []
        self.randomizer = (
            DomainRandomizer(domain_randomization, scenario, n, self.command_filters, self.force_sensor,
                             self.motion_capture)
            if domain_randomization is not None
            else None
        )
        if self.command_filters is not None:  # allocated now, so that resets (and the randomizer) reach its rows
            self.command_filters.reset((n, NUM_AGENTS, 5))
        self._seeded = False
        self._start_states: tuple[EpisodeSnapshot, ...] = ()
        self._start_fraction = 0.0
        self._from_snapshot = np.zeros(n, dtype=bool)
        self._probed = np.zeros(n, dtype=bool)

    # ------------------------------------------------------------------------------ public API
    def reset(self, seed: int | None = None) -> EnvOutput:
        """Start a new episode everywhere; ``seed`` (default 0 on the first call) seeds every environment."""
        if seed is not None or not self._seeded:
            base = 0 if seed is None else int(seed)
            self._rngs = [np.random.default_rng([base, k]) for k in range(self.num_envs)]
            if self.servo_variation is not None:
                self._servo_rngs = [np.random.default_rng([base, k, _SERVO_STREAM]) for k in range(self.num_envs)]
            if self.force_sensor is not None:
                self.force_sensor.seed([base, self.num_envs, _FORCE_STREAM])
            if self.motion_capture is not None:
                self.motion_capture.seed([base, self.num_envs, _MOTION_CAPTURE_STREAM])
            if self.randomizer is not None:
                self.randomizer.seed([base, self.num_envs, _DOMAIN_STREAM])
            self._seeded = True
        everything = np.ones(self.num_envs, dtype=bool)
        self._reset_envs(everything)
        obs = self._observe(self._kinematics())
        return EnvOutput(obs=obs, priv=self._priv.copy(), critic_obs=self._critic_obs(obs))

    def step(self, actions: np.ndarray) -> EnvOutput:
        """Advance every environment by one control period (see the module docstring)."""
        actions = np.asarray(actions, dtype=float)
        if actions.shape != (self.num_envs, NUM_AGENTS, ACT_DIM):
            raise ValueError(
                f"actions must have shape (num_envs, 2, 6) = {(self.num_envs, NUM_AGENTS, ACT_DIM)}, "
                f"got {actions.shape}"
            )
        if not self._seeded:
            raise RuntimeError("call reset() before step()")
        valid = np.isfinite(actions).all(axis=(1, 2))
        actions = np.clip(np.where(valid[:, None, None], actions, 0.0), -1.0, 1.0)
        actions[~valid, :, 5] = self._prev_action[~valid, :, 5]  # safe stop keeps the grip

        reference = actions[..., :5] * VELOCITY_SCALE
        if self.command_filters is not None:
            reference = self.command_filters(
                reference,
                fresh=np.broadcast_to(valid[:, None], (self.num_envs, 2)),
                applied=self._prev_command.reshape(self.num_envs, NUM_AGENTS, 5),
            )
        q = self._robot_q()  # (N, 2, 8)
        if self.zone_monitor is not None:
            kin = self._kinematics()
            reference = self.zone_monitor(
                reference,
                base_xy=self._world_bases(q)[..., :2],
                base_yaw=self._placement_yaw[None, :] + q[..., 2],
                ee_pos=kin["ee_pos"],
                both_grasp=kin["squeeze"].all(axis=1),  # both grippers closed on the object
                table_half_extents=np.array(SceneConfig.table_size) / 2.0,
            )
        reference = np.where(valid[:, None, None], reference, np.nan)  # the filter brakes invalid rows
        offsets = None
        if self._table_clearance is not None:
            offsets = np.repeat(self._table_height + self._table_clearance, NUM_AGENTS)
        result = self.safety.filter_batch(
            q.reshape(-1, 8),
            reference.reshape(-1, 5),
            self._prev_command,
            half_space_offsets=offsets,
            position_targets=self._state[:, self._arm_target_adr].reshape(-1, 3),
            keep_out_points=None if self.safety.keep_out is None else self.partner_bases(q).reshape(-1, 3),
        )
        command = result.u.reshape(self.num_envs, NUM_AGENTS, 5)
        filter_status = result.status.reshape(self.num_envs, NUM_AGENTS)
        self._prev_command = command.reshape(-1, 5).copy()
        self._write_controls(q, command, actions[..., 5])

        self._rollout_control[:] = self._ctrl[:, None, :]
        start = self._state
        self._rollout.rollout(
            self.models,
            self._thread_data,
            self._state,
            self._rollout_control,
            nstep=self.substeps,
            control_spec=mujoco.mjtState.mjSTATE_CTRL,
            skip_checks=True,
            state=self._rollout_state,
            sensordata=self._rollout_sensors,
        )
        expected_time = self._state[:, 0] + self.substeps * self._timestep
        # MuJoCo evaluates sensors before integrating a substep, so the last substep's readings belong
        # to the state one substep before the end: that state is what the robots measure this step.
        self._measured = self._rollout_state[:, -2].copy() if self.substeps > 1 else self._state.copy()
        self._state = self._rollout_state[:, -1].copy()
        self._sensors = self._rollout_sensors[:, -1].copy()
        diverged = self._diverged(expected_time)
        if self.force_sensor is not None or self.motion_capture is not None:
            self._sense(start)

        self._prev_action = actions
        kin = self._kinematics()
        self._outcomes.update(kin["height_above_rest"], kin["squeeze"].all(axis=1))
        self._probed |= kin["probing"].any(axis=1)
        obs = self._observe(kin)
        reward, terms = self._reward(kin)
        self._steps += 1
        self._episode_return += reward
        interventions = result.intervened.reshape(self.num_envs, NUM_AGENTS)
        self._episode_interventions += interventions.sum(axis=1)
        rungs = np.minimum(filter_status, FilterStatus.INVALID_REFERENCE)[..., None] == FALLBACK_RUNGS
        self._episode_rungs += rungs.sum(axis=1)
        limit_violations = self._limit_violations(self._robot_q())
        self._episode_limit_violations += limit_violations

        truncated = (self._steps >= self.episode_steps) & ~diverged
        done = truncated | diverged
        outcome = self._outcomes.outcome(kin["goal_distance"], self.scenario.task.success_radius)
        info: dict[str, np.ndarray] = {
            "invalid_actions": ~valid,
            "interventions": interventions,
            "filter_status": filter_status,
            "filter_reference": reference.copy(),  # the filter's input: after the command filters, NaN where invalid
            "applied_command": command.copy(),
            "watchdog_stop": (
                self.command_filters.watchdog_fired.copy()
                if self.command_filters is not None
                else np.zeros((self.num_envs, NUM_AGENTS), dtype=bool)
            ),
            "episode_filter_rungs": np.where(done[:, None], self._episode_rungs, 0),
            "limit_violations": limit_violations,
            **self._zone_info(),
            "diverged": diverged,
            "goal_distance": kin["goal_distance"],
            "team_grasp": kin["grasp"].all(axis=1),
            "hand_probes_object": kin["probing"],
            "hand_in_object_frame": kin["ee_local"],
            "hand_squeezes": kin["squeeze"],
            "success": done & (outcome == OUTCOME_CODE["success"]),
            "outcome": np.where(done, outcome, -1),
            "episode_return": np.where(done[:, None], self._episode_return, 0.0),
            "episode_interventions": np.where(done, self._episode_interventions, 0),
            "episode_limit_violations": np.where(done, self._episode_limit_violations, 0),
            "reward_track": terms["track"][:, 0].copy(),
            "from_snapshot": done & self._from_snapshot,
        }
        critic_obs = self._critic_obs(obs)
        if done.any():
            info[FINAL_CRITIC_OBS_KEY] = critic_obs.copy()
            info["final_obs"] = obs.copy()
            info[FINAL_STATE_KEY] = self._state.copy()
            self._reset_envs(done)
            fresh = self._observe(self._kinematics())
            obs[done] = fresh[done]
            critic_obs = self._critic_obs(obs)
        info["previous_command"] = self._prev_command.reshape(self.num_envs, NUM_AGENTS, 5).copy()
        return EnvOutput(
            obs=obs,
            priv=self._priv.copy(),
            critic_obs=critic_obs,
            reward=reward.astype(np.float32),
            done=done,
            truncated=truncated,
            info=info,
        )

    def object_knowledge(self) -> list[ObjectKnowledge]:
        """Per environment, the current episode's object as an object-aware controller is told it."""
        if not self._seeded:
            raise RuntimeError("call reset() before object_knowledge()")
        knowledge = []
        for params in self.episode_params:
            assert params is not None
            spec = self.scene.object_spec(params)
            # Robot a's observation turns the object frame by its placement yaw: rotate each grasp point back.
            c, s = np.cos(self._placement_yaw), np.sin(self._placement_yaw)
            gp = spec.grasp_points
            view = np.column_stack([c * gp[:, 0] + s * gp[:, 1], -s * gp[:, 0] + c * gp[:, 1], gp[:, 2]])
            knowledge.append(ObjectKnowledge(
                spec=spec, grasp_points_view=view, center_of_mass=self.scene.unit_mass_frame(params)[1].copy(),
                mass=params.mass, friction=params.friction,
            ))
        return knowledge

    @property
    def episode_probed(self) -> np.ndarray:
        """(N,) bool: whether either hand has probed the object (``info["hand_probes_object"]``) in each
        environment's current episode so far; an episode started from a snapshot carries the snapshot's flag.
        Read after :meth:`reset` or :meth:`step`, it describes the episodes running now (a done environment's
        next one)."""
        return self._probed.copy()

    def snapshot(self, k: int) -> EpisodeSnapshot:
        """Environment ``k``'s episode as it is now (see :class:`EpisodeSnapshot`)."""
        if not self._seeded:
            raise RuntimeError("call reset() before snapshot()")
        if not 0 <= k < self.num_envs:
            raise ValueError(f"environment index {k} outside [0, {self.num_envs})")
        params = self.episode_params[k]
        assert params is not None
        rows = slice(k * NUM_AGENTS, (k + 1) * NUM_AGENTS)
        return EpisodeSnapshot(
            params=params, state=self._state[k].copy(), measured=self._measured[k].copy(),
            sensors=self._sensors[k].copy(), prev_action=self._prev_action[k].copy(),
            prev_force=self._prev_force[k].copy(), prev_command=self._prev_command[rows].copy(),
            steps=int(self._steps[k]), lifted=bool(self._outcomes.lifted[k]), dropped=bool(self._outcomes.dropped[k]),
            probed=bool(self._probed[k]),
        )

    def set_start_states(self, snapshots: Sequence[EpisodeSnapshot], fraction: float) -> None:
        """From the next reset on, start each episode with probability ``fraction`` from a snapshot drawn
        uniformly from ``snapshots`` (module doc); ``fraction = 0`` restores the scene's initial state."""
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"start-state fraction must be in [0, 1], got {fraction}")
        if fraction > 0.0 and not snapshots:
            raise ValueError("a positive start-state fraction needs at least one snapshot")
        for snap in snapshots:
            if snap.params.instance is None:
                foreign = snap.params.object_name not in self.scene.shapes
            else:
                foreign = self.scene.family is None
            if snap.state.shape != (self._nstate,) or foreign:
                raise ValueError("snapshot does not belong to this scene (state size or object differs)")
            if snap.steps >= self.episode_steps:
                raise ValueError(f"snapshot at step {snap.steps} leaves no time in a {self.episode_steps}-step episode")
        self._start_states = tuple(snapshots)
        self._start_fraction = float(fraction)

    def close(self) -> None:
        self._rollout.close()

    def __enter__(self) -> TransportEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------------------ internals
    def _reset_envs(self, mask: np.ndarray) -> None:
        scratch = self._scratch
        restored: list[tuple[int, EpisodeSnapshot]] = []
        for k in np.flatnonzero(mask):
            rng = self._rngs[k]
            if self._start_fraction > 0.0 and rng.random() < self._start_fraction:
                snap = self._start_states[int(rng.integers(len(self._start_states)))]
                restored.append((k, snap))
                params = snap.params
            else:
                params = self._draw_episode(rng)
            model = self.models[k]
            if self.servo_variation is not None:
                self.servo_variation.apply(model, self.servo_variation.sample(self._servo_rngs[k]))
            self.scene.apply_episode(model, scratch, params)
            mujoco.mj_getState(model, scratch, self._state[k], _STATE_SPEC)
            self._sensors[k] = scratch.sensordata
            self._measured[k] = self._state[k]
            self.episode_params[k] = params
            spec = self.scene.object_spec(params)
            self._grasp_local[k] = spec.grasp_points
            self._rest_height[k] = scratch.xpos[self.scene.object_body][2]
            self._table_height[k] = params.table_height
            self._priv[k] = self.privileged_information(params)
        self._prev_force[mask] = self._fingertip_forces(self._sensors[mask])
        self._prev_action[mask] = 0.0
        self._steps[mask] = 0
        self._outcomes.reset(mask)
        self._episode_return[mask] = 0.0
        self._episode_interventions[mask] = 0
        self._episode_limit_violations[mask] = 0
        self._episode_rungs[mask] = 0
        self._prev_command[np.repeat(mask, NUM_AGENTS)] = 0.0
        if self.randomizer is not None:  # this episode's link and sensors, before they reset the rows
            self.randomizer.draw(mask)
        if self.command_filters is not None:
            self.command_filters.reset(mask=mask)
        if self.zone_monitor is not None:
            self.zone_monitor.reset(mask)
        self._from_snapshot[mask] = False
        self._probed[mask] = False
        for k, snap in restored:
            self._from_snapshot[k] = True
            self._probed[k] = snap.probed
            self._state[k], self._measured[k], self._sensors[k] = snap.state, snap.measured, snap.sensors
            self._prev_action[k], self._prev_force[k] = snap.prev_action, snap.prev_force
            self._prev_command[k * NUM_AGENTS : (k + 1) * NUM_AGENTS] = snap.prev_command
            self._steps[k] = snap.steps
            self._outcomes.lifted[k], self._outcomes.dropped[k] = snap.lifted, snap.dropped
        rows = np.flatnonzero(mask)
        if self.force_sensor is not None:
            self.force_sensor.reset(rows, self._fingertip_forces(self._sensors[rows]))
            fresh = mask & ~self._from_snapshot
            self._prev_force[fresh] = self.force_sensor.value[fresh]
        if self.motion_capture is not None:
            self.motion_capture.reset(rows, self._capture_reading(self._measured[rows], self._sensors[rows]))

    def _draw_episode(self, rng: np.random.Generator) -> EpisodeParams:
        """One episode's object and randomization: a family instance in a share ``family.share`` of the episodes
        (picked uniformly from the pool), else one of ``objects.names``; mass, friction and table height uniform.
        Without a family nothing extra is drawn, so the episode streams are those of a scenario without it."""
        family = self.scenario.family.share
        if family > 0.0 and rng.random() < family:
            instance = self.family_pool[int(rng.integers(len(self.family_pool)))]
            drawn = sample_episode_params(rng, (f"family/{instance.member}",), self.randomization)
            return dataclasses.replace(drawn, instance=instance)
        return sample_episode_params(rng, self.scenario.objects.names, self.randomization)

    def privileged_information(self, params: EpisodeParams) -> np.ndarray:
        """p of both robots (2, priv_dim) for an episode of ``params`` (observations module doc)."""
        spec = self.scene.object_spec(params)
        if self.privileged == "one_hot":
            one_hot = np.array([name == params.object_name for name in self.one_hot_shapes], dtype=float)
            row = np.concatenate([one_hot, [params.mass, params.friction], spec.extents()])
            return np.repeat(row[None], NUM_AGENTS, axis=0)
        signature = (params.instance.signature if params.instance is not None
                     else self._catalog_signatures[params.object_name])
        center_of_mass = self.scene.unit_mass_frame(params)[1]
        return object_descriptor(spec.grasp_points, signature, center_of_mass, params.mass, params.friction)

    def prior_privileged_information(self) -> np.ndarray:
        """E[p] of both robots (2, priv_dim) under the scenario's sampling: objects as :meth:`_draw_episode` draws
        them (the pool's instances equally likely), mass and friction at the middle of their uniform ranges.
        With the one-hot: the shapes' mean one-hot and mean extents."""
        mass, friction = float(np.mean(self.randomization.mass)), float(np.mean(self.randomization.friction))
        table = float(np.mean(self.randomization.table_height))
        names = self.scenario.objects.names
        share = self.scenario.family.share
        if self.privileged == "one_hot" and share == 0.0:  # the paper's mode, computed as Table I's runs did
            one_hot = np.array([[name == shape for shape in self.one_hot_shapes] for name in names], dtype=float)
            extents = np.array([self.scene.shapes[name].spec.extents() for name in names], dtype=float)
            row = np.concatenate([one_hot.mean(axis=0), [mass, friction], extents.mean(axis=0)])
            return np.repeat(row[None], NUM_AGENTS, axis=0).astype(np.float32)
        draws = [(EpisodeParams(name, mass, friction, table), (1.0 - share) / len(names)) for name in names]
        pool = self.family_pool
        draws += [(EpisodeParams(f"family/{i.member}", mass, friction, table, instance=i), share / len(pool))
                  for i in pool]
        return sum(weight * self.privileged_information(params) for params, weight in draws).astype(np.float32)

    def _home_relative_quat(self) -> np.ndarray:
        """Relative orientation (ee to object) at the home pose over a level object: the sign reference."""
        self.robot_model.update(HOME_QPOS)
        rot = self.robot_model.frame_placement(self._ee_frame).rotation
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rot).ravel())
        reference = quat_multiply(quat_conjugate(quat), np.array([1.0, 0, 0, 0]))
        return reference / np.linalg.norm(reference)

    def _robot_q(self, state: np.ndarray | None = None) -> np.ndarray:
        """(N, 2, 8) joint configurations of both robots in ``state`` (default: the current state)."""
        return (self._state if state is None else state)[:, self._robot_q_columns]

    def _zone_info(self) -> dict[str, np.ndarray]:
        """``zone`` (N, 2): 0 free, 1 slowed, 2 stopped; ``estop`` (N,) latched; ``estop_reason`` (N,) its code
        (text in :data:`~hybrid_transport.deploy.safety_zones.ESTOP_REASONS`, numbers in
        ``zone_monitor.estop_message``)."""
        monitor = self.zone_monitor
        if monitor is None:
            n = self.num_envs
            return {"zone": np.zeros((n, NUM_AGENTS), dtype=np.int64), "estop": np.zeros(n, dtype=bool),
                    "estop_reason": np.zeros(n, dtype=np.int64)}
        return {"zone": monitor.zone.copy(), "estop": monitor.estop.copy(), "estop_reason": monitor.estop_reason.copy()}

    def _world_bases(self, q: np.ndarray) -> np.ndarray:
        """(N, 2, 3): each robot's base origin in the world frame, from configurations (N, 2, 8)."""
        world = np.empty((self.num_envs, NUM_AGENTS, 3))
        for r, (rotation, origin) in enumerate(self._world_from_robot):
            local = np.zeros((self.num_envs, 3))
            local[:, :2] = q[:, r, :2]
            world[:, r] = local @ rotation.T + origin
        return world

    def partner_bases(self, q: np.ndarray) -> np.ndarray:
        """(N, 2, 3): for robot r, the partner's base origin in robot r's own origin frame (the frame
        its configuration and the safety filter's keep-out point live in), from configurations (N, 2, 8)."""
        world = np.empty((self.num_envs, NUM_AGENTS, 3))
        for r, (rotation, origin) in enumerate(self._world_from_robot):
            local = np.zeros((self.num_envs, 3))
            local[:, :2] = q[:, r, :2]
            world[:, r] = local @ rotation.T + origin
        out = np.empty_like(world)
        for r, (rotation, origin) in enumerate(self._world_from_robot):
            out[:, r] = (world[:, 1 - r] - origin) @ rotation
        return out

    def _write_controls(self, q: np.ndarray, command: np.ndarray, gripper: np.ndarray) -> None:
        """Base-frame (vx, vy) -> the base's slide joints (robot origin frame), arm rates as they are."""
        yaw = q[..., 2]
        c, s = np.cos(yaw), np.sin(yaw)
        joint_rates = np.zeros((self.num_envs, NUM_AGENTS, 6))
        joint_rates[..., 0] = c * command[..., 0] - s * command[..., 1]
        joint_rates[..., 1] = s * command[..., 0] + c * command[..., 1]
        joint_rates[..., 3:] = command[..., 2:]
        self._ctrl[:, self._velocity_actuators] = joint_rates  # (2, 6) actuator ids: both robots at once
        self._ctrl[:, self._gripper_actuators] = gripper

    def _fingertip_forces(self, sensors: np.ndarray) -> np.ndarray:
        """(..., 2, 6): per robot, the left then right fingertip force on the pad, in the fingertip frame.

        MuJoCo's force sensor reports what the finger exerts on the pad; the pad is nearly massless,
        so the force the environment exerts on it (what a fingertip sensor measures) is its negative.
        """
        return -_zero_nonfinite(sensors[..., self._force_adr])

    def _capture_reading(self, states: np.ndarray, sensors: np.ndarray) -> np.ndarray:
        """(..., 21): the motion capture's true reading (object, then each end-effector: position, quaternion)
        at full-physics ``states`` (..., nstate) with their ``sensors`` (..., nsensordata)."""
        start = self._qpos_offset + self._obj_adr
        states, sensors = _zero_nonfinite(states), _zero_nonfinite(sensors)
        return MotionCaptureModel.reading(
            states[..., start : start + 3], states[..., start + 3 : start + 7],
            sensors[..., self._ee_pos_adr], sensors[..., self._ee_quat_adr],
        )

    def _sense(self, start: np.ndarray) -> None:
        """Feed the enabled sensor models the step's substep readings; ``start`` is the state the step began at.

        The rollout's sensors of substep j were evaluated at the state before it: ``start`` for j = 0, the
        rollout's state j - 1 after that; its instants are ``round(t_0 / dt) + j``.
        """
        first = np.rint(start[:, 0] / self._timestep).astype(np.int64)
        if self.force_sensor is not None:
            self.force_sensor.update(first, self._fingertip_forces(self._rollout_sensors))
        if self.motion_capture is not None:
            states = np.concatenate([start[:, None], self._rollout_state[:, :-1]], axis=1)
            self.motion_capture.update(first, self._capture_reading(states, self._rollout_sensors))

    def _diverged(self, expected_time: np.ndarray) -> np.ndarray:
        state = self._state
        finite = np.isfinite(state).all(axis=1)
        qvel = state[:, self._qvel_offset : self._qvel_offset + self._nv]
        if not finite.all():
            qvel = np.nan_to_num(qvel, nan=np.inf)
        fast = np.abs(qvel).max(axis=1) > MAX_JOINT_SPEED
        clock = np.abs(state[:, 0] - expected_time) > 1e-6
        return ~finite | fast | clock

    def _kinematics(self) -> dict[str, np.ndarray]:
        """World poses and derived quantities the observations and rewards share."""
        n = self.num_envs
        # Everything is read at the measured state (see step); a diverged env is reset right after,
        # so non-finite values are zeroed only to keep the arithmetic quiet.
        measured = _zero_nonfinite(self._measured)
        sensors = _zero_nonfinite(self._sensors)
        q = self._robot_q(measured)
        robot_sensors = sensors[:, self._robot_sensor_columns]  # (N, 2, 13)
        ee_pos = robot_sensors[..., 0:3]  # (N, 2, 3), world frame, from the framepos sensors
        ee_quat = robot_sensors[..., 3:7]  # (N, 2, 4)
        obj = self._qpos_offset + self._obj_adr
        obj_pos = measured[:, obj : obj + 3].copy()
        obj_quat = measured[:, obj + 3 : obj + 7]
        obj_quat = obj_quat / _norm(obj_quat, axis=1, keepdims=True)
        obj_rot = quat_to_matrix(obj_quat)
        grasp_world = obj_pos[:, None, :] + np.einsum("nij,nkj->nki", obj_rot, self._grasp_local)
        force = -robot_sensors[..., 7:13]  # (N, 2, 6), as _fingertip_forces
        reach = _norm(ee_pos - grasp_world, axis=-1)
        squeeze = squeezing(force.reshape(n, 2, 2, 3), self.reward_params)
        grasp = squeeze & (reach < self.reward_params.grasp_radius)
        goal_distance = _norm(obj_pos - self.goal, axis=1)
        ee_local = in_object_frame(ee_pos, obj_pos, obj_rot)
        finger_closed = q[..., 6:8] < self.scenario.observation.finger_closed_below
        probing = hand_probes_object(
            ee_local, self._information_box, finger_closed, force.reshape(n, 2, 2, 3), self.reward_params.contact_force,
        )
        return {
            "q": q,
            "finger_closed": finger_closed,
            "ee_pos": ee_pos,
            "ee_quat": ee_quat,
            "obj_pos": obj_pos,
            "obj_quat": obj_quat,
            "obj_up_z": obj_rot[:, 2, 2],
            "force": force,
            "reach": reach,
            "grasp": grasp,
            "squeeze": squeeze,
            "probing": probing,
            "ee_local": ee_local,
            "goal_distance": goal_distance,
            "height_above_rest": obj_pos[:, 2] - self._rest_height,
        }

    def _observe(self, kin: dict[str, np.ndarray]) -> np.ndarray:
        n = self.num_envs
        obs = np.zeros((n, 2, OBS_DIM))
        q = kin["q"]
        if self.motion_capture is None:
            obj_pos, obj_quat, ee_pos, ee_quat = kin["obj_pos"], kin["obj_quat"], kin["ee_pos"], kin["ee_quat"]
        else:
            obj_pos, obj_quat, ee_pos, ee_quat = self.motion_capture.poses()
        force = kin["force"] if self.force_sensor is None else self.force_sensor.value
        observed_obj = obj_pos[:, None, :]  # one reading for both robots (broadcast)
        obj_quat = quat_multiply(obj_quat[:, None, :], self._object_turn[None])
        yaw = self._placement_yaw[None, :] + q[..., 2]
        obs[..., 0:6] = self._prev_action
        obs[..., 6:9] = q[..., 3:6]
        obs[..., 9:11] = kin["finger_closed"]
        obs[..., 11:14] = yaw_rotate_into(self.goal - observed_obj, yaw)
        obs[..., 14:21] = relative_pose(ee_pos, ee_quat, observed_obj, obj_quat, self._quat_hemisphere)
        obs[..., 21:27] = ternary_force(force, self._prev_force, self.scenario.observation.force_threshold)
        self._prev_force = force.copy()
        return obs.astype(np.float32)

    def _critic_obs(self, obs: np.ndarray) -> np.ndarray:
        """concat(o_i, o_j, p_i) for each agent i."""
        critic = np.empty((self.num_envs, 2, 2 * OBS_DIM + self.priv_dim), dtype=np.float32)
        critic[..., :OBS_DIM] = obs
        critic[..., OBS_DIM : 2 * OBS_DIM] = obs[:, ::-1]
        critic[..., 2 * OBS_DIM :] = self._priv
        return critic

    def _reward(self, kin: dict[str, np.ndarray]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        return compute_rewards(
            kin["reach"], kin["grasp"], kin["goal_distance"], kin["obj_up_z"], kin["height_above_rest"],
            self.reward_params,
        )

    def _limit_violations(self, q: np.ndarray, tolerance: float = 1e-3) -> np.ndarray:
        """Per env: joints (arm, both robots) beyond their position limits by more than ``tolerance``."""
        lower = self.robot_model.q_lower[3:6]
        upper = self.robot_model.q_upper[3:6]
        arm = q[..., 3:6]
        return ((arm < lower - tolerance) | (arm > upper + tolerance)).sum(axis=(1, 2))

