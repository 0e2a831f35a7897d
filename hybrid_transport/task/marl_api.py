"""The transport task through the MARL ecosystem's APIs: a PettingZoo parallel env and a Gymnasium vector env.

Both adapters translate :class:`~hybrid_transport.task.env.TransportEnv`; they never re-implement a step. The
scenario (file path or :class:`~hybrid_transport.config.scenario.Scenario`) defines everything, as for every run.

``parallel_env(scenario)`` -> :class:`TransportParallelEnv`, a PettingZoo ``ParallelEnv`` over *one*
environment: agents ``robot_0`` and ``robot_1``, each observing its 27-D local observation and acting with
6-D commands; ``state()`` is the centralized critic's input ``concat(o_0, o_1, p_0)`` (robot 0's critic input;
robot i's is ``concat(o_i, o_j, p_i)``, its own observation and privileged information first and last). An
episode ends for both agents at once: ``terminated`` on a diverged simulation, ``truncated`` at the time limit
(the task has no other early end); ``agents`` is then empty and ``reset()`` starts the next episode. The
observations returned at the last step are the episode's last ones (the environment's internal autoreset is
hidden).

``vector_env(scenario)`` -> :class:`TransportVectorEnv`, a Gymnasium ``VectorEnv`` over the scenario's
``sim.num_envs`` batched environments with one sub-environment per robot, agent-major within an environment:
sub-environment ``2 k + i`` is robot ``i`` of environment ``k`` (SuperSuit's convention for a parallel env as a
vector env, so a single-agent learner trains one policy shared by both robots, each on its local observation).
Autoreset is Gymnasium 1.x's ``SAME_STEP``: where an episode ends, the returned observation is the first of the
next episode, ``info["final_obs"]`` (object array, ``None`` elsewhere) holds the last one and
``info["final_info"]`` the finished episode's info, each with its ``_key`` mask.

Spaces (float32 Box; the 27 observation slices of :mod:`hybrid_transport.task.observations`):

===================  ==================================================================================
previous action      [-1, 1] (actions are clipped there)
arm joints           unbounded (m, rad): MuJoCo's joint limits are soft, and a joint driven onto its stop
                     passes it (measured: wrist_flex 0.22 rad past its range with the safety filter off under
                     bang-bang commands); the nominal ranges are arm_lift [0, 0.69] m, arm_flex [-2.62, 0],
                     wrist_flex [-1.92, 1.22] rad
fingers closed       [0, 1] (each is 0 or 1)
goal vector          unbounded (m): goal minus the observed object position
object pose in ee    position unbounded (m), unit quaternion in [-1, 1]
ternary force        [-1, 1] (each is -1, 0 or +1)
privileged p         shape one-hot [0, 1], mass and friction within the scenario's randomization ranges,
                     bounding-box extents [0, inf) m
action               [-1, 1]: base vx, vy, arm_lift, arm_flex, wrist_flex rates, gripper torque
===================  ==================================================================================

Rendering (``render_mode`` in the constructors, :data:`RENDER_MODES`; :mod:`hybrid_transport.task.env_rendering`):
``"rgb_array"`` makes ``render()`` return (height, width, 3) uint8 frames from the videos' renderer and camera (no
overlay; ``width`` and ``height`` default to the videos' 1280x720): the parallel env's one environment (after the
episode's last step, its final state), the vector env a tuple with one frame per sub-environment as Gymnasium's
vector wrappers expect (both robots of an environment share its frame; every environment is rendered).
``"human"`` shows environment 0 in MuJoCo's interactive viewer at every ``reset`` and ``step``, paced to the
control period, and ``render()`` returns None; it needs a display, refused at construction without one
(:class:`~hybrid_transport.config.schema.InputError`). With no render mode, ``render()`` warns and returns None, as
the libraries' own environments do. ``metadata["render_fps"]`` is the control rate.

Infos carry every key of the environment's ``info`` (success, the outcome, safety-filter interventions and
solver failures, joint-limit violations, divergence, episode totals; keys the environment gains pass through
too), per agent: an array whose leading dimensions are (environments, agents) gives each agent its own entry,
any other per-environment array is shared by both. ``outcome`` is translated from its code into its name in
:data:`hybrid_transport.task.rewards.OUTCOMES` (``success``, ``grasp_lift``, ``drop``, ``transport``), or
``"running"`` before the episode's end.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from pettingzoo import ParallelEnv

from hybrid_transport.config.scenario import Scenario, load_scenario
from hybrid_transport.kinematics.robot_model import ACT_DIM
from hybrid_transport.sim.rendering import VIDEO_HEIGHT, VIDEO_WIDTH
from hybrid_transport.task.env import NUM_AGENTS, TransportEnv
from hybrid_transport.task.env_api import FINAL_CRITIC_OBS_KEY, FINAL_STATE_KEY, EnvOutput
from hybrid_transport.task.env_rendering import EnvironmentFrames, EnvironmentViewer, require_display
from hybrid_transport.task.observations import DESCRIPTOR_DIM, DESCRIPTOR_NAMES, OBS_DIM, OBS_SLICES
from hybrid_transport.task.rewards import OUTCOMES

AGENTS = tuple(f"robot_{i}" for i in range(NUM_AGENTS))
RUNNING = "running"
#: the environment's autoreset keys: the adapters return them in their own API's form
_FINAL_KEYS = ("final_obs", FINAL_CRITIC_OBS_KEY, FINAL_STATE_KEY)
#: the adapters' render modes (module docstring)
RENDER_MODES = ("human", "rgb_array")


def _as_scenario(scenario: Scenario | str | Path) -> Scenario:
    return scenario if isinstance(scenario, Scenario) else load_scenario(scenario)


def observation_bounds() -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the 27-D local observation (module table)."""
    low = np.full(OBS_DIM, -np.inf, dtype=np.float32)
    high = np.full(OBS_DIM, np.inf, dtype=np.float32)
    for name in ("prev_action", "object_quat_in_ee", "force_ternary"):
        low[OBS_SLICES[name]], high[OBS_SLICES[name]] = -1.0, 1.0
    low[OBS_SLICES["fingers_closed"]], high[OBS_SLICES["fingers_closed"]] = 0.0, 1.0
    return low, high


def privileged_bounds(env: TransportEnv) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of a robot's privileged information p_i: one-hot, mass, friction, extents (module table), or
    the descriptor's (:data:`~hybrid_transport.task.observations.DESCRIPTOR_NAMES`: positions unbounded, sizes
    >= 0, the fill in [0, 1], mass and friction in their ranges)."""
    shapes = len(env.one_hot_shapes)
    ranges = env.randomization
    if env.privileged == "descriptor":
        low, high = np.full(DESCRIPTOR_DIM, -np.inf), np.full(DESCRIPTOR_DIM, np.inf)
        for name in ("section_width", "section_height", "length"):
            low[DESCRIPTOR_NAMES.index(name)] = 0.0
        fill = DESCRIPTOR_NAMES.index("section_fill")
        low[fill], high[fill] = 0.0, 1.0
        mass, friction = DESCRIPTOR_NAMES.index("mass"), DESCRIPTOR_NAMES.index("friction")
        (low[mass], high[mass]), (low[friction], high[friction]) = ranges.mass, ranges.friction
        return low.astype(np.float32), high.astype(np.float32)
    low = np.concatenate([np.zeros(shapes), [ranges.mass[0], ranges.friction[0]], np.zeros(3)])
    high = np.concatenate([np.ones(shapes), [ranges.mass[1], ranges.friction[1]], np.full(3, np.inf)])
    return low.astype(np.float32), high.astype(np.float32)


def _box(low: np.ndarray, high: np.ndarray) -> gymnasium.spaces.Box:
    return gymnasium.spaces.Box(low=low, high=high, dtype=np.float32)


def _action_space() -> gymnasium.spaces.Box:
    return gymnasium.spaces.Box(low=-1.0, high=1.0, shape=(ACT_DIM,), dtype=np.float32)


def _batched(value: Any, num_envs: int) -> bool:
    """Whether ``value`` is a per-environment array (leading dimension N)."""
    return isinstance(value, np.ndarray) and value.ndim > 0 and value.shape[0] == num_envs


def _per_agent(value: Any, num_envs: int) -> Any:
    """``value`` (N, ...) or (N, A, ...) as (N * A, ...) in agent-major order; anything else unchanged."""
    if not _batched(value, num_envs):
        return value
    if value.ndim >= 2 and value.shape[1] == NUM_AGENTS:
        return value.reshape(num_envs * NUM_AGENTS, *value.shape[2:])
    return np.repeat(value, NUM_AGENTS, axis=0)


def _outcome_names(codes: np.ndarray) -> np.ndarray:
    """Outcome codes (-1 while running) as names."""
    names = np.array((*OUTCOMES, RUNNING), dtype=object)
    return names[np.where(codes < 0, len(OUTCOMES), codes)]


def _translated_info(info: dict[str, Any], num_envs: int) -> tuple[dict[str, Any], set[str]]:
    """The environment's info per sub-environment (N * A rows), outcome codes as names, autoreset keys left out;
    and the keys that were per-environment arrays (the others are passed on as they are)."""
    out: dict[str, Any] = {}
    batched: set[str] = set()
    for key, value in info.items():
        if key in _FINAL_KEYS:
            continue
        if _batched(value, num_envs):
            batched.add(key)
        out[key] = _per_agent(_outcome_names(value) if key == "outcome" else value, num_envs)
    return out, batched


def _check_render_mode(mode: str | None) -> None:
    """Refuse a render mode that is not one of :data:`RENDER_MODES` (ValueError), and ``"human"`` without a display
    (:class:`~hybrid_transport.config.schema.InputError`): before the environment is built."""
    if mode is not None and mode not in RENDER_MODES:
        raise ValueError(f"render_mode = {mode!r} is not a render mode: allowed None, "
                         f"{', '.join(repr(m) for m in RENDER_MODES)}")
    if mode == "human":
        require_display("render_mode='human'")


class _Rendering:
    """An adapter's ``render_mode`` (module docstring, checked by :func:`_check_render_mode`): the viewer of
    environment 0 (``"human"``), offscreen frames of environments ``shown`` (``"rgb_array"``), or nothing (None)."""

    def __init__(self, env: TransportEnv, mode: str | None, shown: range, width: int, height: int) -> None:
        self.mode = mode
        self.viewer = EnvironmentViewer(env, what="render_mode='human'") if mode == "human" else None
        self.frames = ([EnvironmentFrames(env, k, width=width, height=height) for k in shown]
                       if mode == "rgb_array" else [])

    def new_episodes(self, mask: np.ndarray | None = None) -> None:
        """The environments where ``mask`` (default: all) started an episode."""
        for view in ([self.viewer] if self.viewer is not None else []) + self.frames:
            if mask is None or mask[view.k]:
                view.new_episode()

    def show(self, state: np.ndarray | None = None) -> None:
        """In ``"human"`` mode, show environment 0 in ``state`` (default: its current state)."""
        if self.viewer is not None:
            self.viewer.show(state)

    def render(self, state: np.ndarray | None = None) -> list[np.ndarray] | None:
        """One frame per shown environment in ``"rgb_array"`` mode (``state`` for the first, default: the current
        ones); None otherwise, with a warning without a render mode."""
        if self.mode is None:
            gymnasium.logger.warn("You are calling render method without specifying any render mode. "
                                  "You can specify the render_mode at initialization, e.g. render_mode='rgb_array'")
            return None
        if self.mode == "human":
            return None
        return [view.render(state if i == 0 else None) for i, view in enumerate(self.frames)]

    def close(self) -> None:
        if self.viewer is not None:
            self.viewer.close()
        for view in self.frames:
            view.close()


class TransportParallelEnv(ParallelEnv):
    """PettingZoo parallel API over one :class:`TransportEnv` environment (module docstring)."""

    metadata = {"name": "hybrid_transport_v0", "render_modes": list(RENDER_MODES)}

    def __init__(self, scenario: Scenario | str | Path, *, safety_filter: bool | None = None,
                 render_mode: str | None = None, width: int = VIDEO_WIDTH, height: int = VIDEO_HEIGHT) -> None:
        _check_render_mode(render_mode)
        self.scenario = _as_scenario(scenario)
        self.env = TransportEnv(self.scenario, safety_filter=safety_filter, num_envs=1)
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.env.control_period}
        self._rendering = _Rendering(self.env, render_mode, range(1), width, height)
        self.render_mode = render_mode
        self._final_state: np.ndarray | None = None
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        obs_low, obs_high = observation_bounds()
        priv_low, priv_high = privileged_bounds(self.env)
        observation = _box(obs_low, obs_high)
        self.observation_spaces = {agent: observation for agent in AGENTS}
        self.action_spaces = {agent: _action_space() for agent in AGENTS}
        self.state_space = _box(
            np.concatenate([obs_low, obs_low, priv_low]), np.concatenate([obs_high, obs_high, priv_high])
        )
        self._state: np.ndarray | None = None

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.action_spaces[agent]

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        """Start an episode; ``seed`` reseeds the environment (``None`` continues its random stream);
        ``options`` is part of the API and unused (the scenario defines the episode)."""
        out = self.env.reset(seed=seed)
        self.agents = list(AGENTS)
        self._state = out.critic_obs[0, 0]
        self._final_state = None
        self._rendering.new_episodes()
        self._rendering.show()
        return self._by_agent(out.obs[0]), {agent: {} for agent in AGENTS}

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        """One control step of both robots; ``actions`` maps each agent to its 6-D command in [-1, 1]."""
        if not self.agents:
            raise RuntimeError("the episode is over (or reset() was never called): call reset() first")
        missing = [agent for agent in AGENTS if agent not in actions]
        unknown = sorted(set(actions) - set(AGENTS))
        if missing or unknown:
            raise ValueError(f"actions need exactly the agents {list(AGENTS)}: missing {missing}, unknown {unknown}")
        joint = np.stack([np.asarray(actions[agent], dtype=float).reshape(-1) for agent in AGENTS])
        if joint.shape != (NUM_AGENTS, ACT_DIM):
            raise ValueError(f"each agent's action must have {ACT_DIM} components, got shape {joint.shape[1:]}")
        out = self.env.step(joint[None])
        done = bool(out.done[0])
        obs, state = out.obs[0], out.critic_obs[0, 0]
        if done:  # the environment has already reset: report the finished episode's last observation
            obs, state = out.info["final_obs"][0], out.info[FINAL_CRITIC_OBS_KEY][0, 0]
            self._final_state = out.info[FINAL_STATE_KEY][0]
            self.agents = []
        self._state = state
        self._rendering.show(self._final_state)
        truncated = bool(out.truncated[0])
        terminated = done and not truncated
        info, batched = _translated_info(out.info, 1)
        return (
            self._by_agent(obs),
            {agent: float(out.reward[0, i]) for i, agent in enumerate(AGENTS)},
            {agent: terminated for agent in AGENTS},
            {agent: truncated for agent in AGENTS},
            {agent: {key: value[i] if key in batched else value for key, value in info.items()}
             for i, agent in enumerate(AGENTS)},
        )

    def state(self) -> np.ndarray:
        """Robot 0's critic input concat(o_0, o_1, p_0) at the current step."""
        if self._state is None:
            raise RuntimeError("call reset() before state()")
        return self._state

    def render(self) -> np.ndarray | None:
        """The current frame in ``"rgb_array"`` mode (after the episode's last step, its final state); None in
        ``"human"`` mode (each step is shown) and, with a warning, without a render mode."""
        frames = self._rendering.render(self._final_state)
        return None if frames is None else frames[0]

    def close(self) -> None:
        self._rendering.close()
        self.env.close()

    @staticmethod
    def _by_agent(obs: np.ndarray) -> dict[str, np.ndarray]:
        return {agent: obs[i] for i, agent in enumerate(AGENTS)}


class TransportVectorEnv(VectorEnv):
    """Gymnasium vector API over the batched :class:`TransportEnv`, one sub-environment per robot (module doc)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": list(RENDER_MODES)}

    def __init__(
        self, scenario: Scenario | str | Path, *, safety_filter: bool | None = None, num_envs: int | None = None,
        render_mode: str | None = None, width: int = VIDEO_WIDTH, height: int = VIDEO_HEIGHT,
    ) -> None:
        _check_render_mode(render_mode)
        self.scenario = _as_scenario(scenario)
        self.env = TransportEnv(self.scenario, safety_filter=safety_filter, num_envs=num_envs)
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.env.control_period}
        self._rendering = _Rendering(self.env, render_mode, range(self.env.num_envs), width, height)
        self.render_mode = render_mode
        self.num_envs = self.env.num_envs * NUM_AGENTS
        self.single_observation_space = _box(*observation_bounds())
        self.single_action_space = _action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start new episodes everywhere (``seed`` and ``options`` as for the parallel env);
        ``info["critic_obs"]`` (num_envs, C) is each robot's critic input concat(o_i, o_j, p_i)."""
        out = self.env.reset(seed=seed)
        self._rendering.new_episodes()
        self._rendering.show()
        return self._obs(out), self._with_masks({"critic_obs": self._critic_obs(out)})

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One control step; ``actions`` (num_envs, 6), row ``2 k + i`` for robot ``i`` of environment ``k``."""
        actions = np.asarray(actions, dtype=float)
        if actions.shape != (self.num_envs, ACT_DIM):
            raise ValueError(f"actions must have shape (num_envs, {ACT_DIM}) = {(self.num_envs, ACT_DIM)}, "
                             f"got {actions.shape}")
        out = self.env.step(actions.reshape(self.env.num_envs, NUM_AGENTS, ACT_DIM))
        n = self.env.num_envs
        if out.done[0]:  # environment 0's final state in the model it ran in, then its next episode's
            self._rendering.show(out.info[FINAL_STATE_KEY][0])
        self._rendering.new_episodes(out.done)
        self._rendering.show()
        done = _per_agent(out.done, n)
        truncated = _per_agent(out.truncated, n)
        translated, _ = _translated_info(out.info, n)
        info = self._with_masks({**translated, "critic_obs": self._critic_obs(out)})
        if done.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            last = _per_agent(out.info["final_obs"], n)
            for j in np.flatnonzero(done):
                final_obs[j] = last[j]
            final_info = {key: value for key, value in info.items() if not key.startswith("_")}
            final_info[FINAL_CRITIC_OBS_KEY] = _per_agent(out.info[FINAL_CRITIC_OBS_KEY], n)
            final_info = self._with_masks(final_info, mask=done)
            info.update({"final_obs": final_obs, "_final_obs": done.copy(),
                         "final_info": final_info, "_final_info": done.copy()})
        return self._obs(out), _per_agent(out.reward, n).astype(np.float64), done & ~truncated, truncated, info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """In ``"rgb_array"`` mode, one frame per sub-environment (robot ``i`` of environment ``k`` shows environment
        ``k``, the same array for both robots); None in ``"human"`` mode and, with a warning, without a render mode."""
        frames = self._rendering.render()
        return None if frames is None else tuple(frame for frame in frames for _ in range(NUM_AGENTS))

    def close_extras(self, **kwargs: Any) -> None:
        self._rendering.close()
        self.env.close()

    def _obs(self, out: EnvOutput) -> np.ndarray:
        return out.obs.reshape(self.num_envs, OBS_DIM)

    def _critic_obs(self, out: EnvOutput) -> np.ndarray:
        return out.critic_obs.reshape(self.num_envs, -1)

    def _with_masks(self, info: dict[str, Any], mask: np.ndarray | None = None) -> dict[str, Any]:
        """Gymnasium's info layout: each key with its boolean ``_key`` mask (all sub-environments by default)."""
        mask = np.ones(self.num_envs, dtype=bool) if mask is None else mask
        return {**info, **{f"_{key}": mask.copy() for key in info}}


def parallel_env(scenario: Scenario | str | Path, *, safety_filter: bool | None = None, render_mode: str | None = None,
                 width: int = VIDEO_WIDTH, height: int = VIDEO_HEIGHT) -> TransportParallelEnv:
    """The scenario's task as a PettingZoo parallel environment (one environment, two agents), rendered as
    ``render_mode`` says (module docstring)."""
    return TransportParallelEnv(scenario, safety_filter=safety_filter, render_mode=render_mode, width=width,
                                height=height)


def vector_env(
    scenario: Scenario | str | Path, *, safety_filter: bool | None = None, num_envs: int | None = None,
    render_mode: str | None = None, width: int = VIDEO_WIDTH, height: int = VIDEO_HEIGHT,
) -> TransportVectorEnv:
    """The scenario's batched task as a Gymnasium vector environment of 2 * ``num_envs`` robots
    (``num_envs`` defaults to the scenario's ``sim.num_envs``), rendered as ``render_mode`` says (module
    docstring)."""
    return TransportVectorEnv(scenario, safety_filter=safety_filter, num_envs=num_envs, render_mode=render_mode,
                              width=width, height=height)
