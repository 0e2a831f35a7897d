"""The batched two-agent environment API that the MAPPO learning core is written against.

An environment runs ``num_envs`` (N) copies of the task in lock step, each with ``num_agents`` (A = 2) robots.
Every call returns an :class:`EnvOutput` holding numpy float32 arrays:

- ``obs``        (N, A, obs_dim): local observation o_i of each agent (27-D in the transport task);
- ``priv``       (N, A, priv_dim): privileged object information p_i of each agent, as agent i is given it
  (TransportEnv gives both agents of an environment the same vector);
- ``critic_obs`` (N, A, 2 * obs_dim + priv_dim): the centralized critic's input of agent i, concat(o_i, o_j, p_i).

After :meth:`MultiAgentVecEnv.step` the output also carries

- ``reward``    (N, A) float: reward r_i of each agent for the step just taken;
- ``done``      (N,) bool: the episode of env k ended at this step, for any reason (termination or time limit);
- ``truncated`` (N,) bool: the episode ended because of the time limit. ``truncated`` implies ``done``;
  ``done & ~truncated`` is a true termination (the value of what follows is zero);
- ``info``      dict of (N, ...) arrays. Environments reset themselves: where ``done[k]`` the returned
  ``obs/priv/critic_obs`` of env k are the first ones of its next episode, and ``info["final_critic_obs"]``
  (N, A, C) holds the last critic input of the finished episode, from which a truncated episode is bootstrapped.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from hybrid_transport.task.env_api import FINAL_CRITIC_OBS_KEY, EnvOutput

__all__ = ["FINAL_CRITIC_OBS_KEY", "EnvOutput", "MultiAgentVecEnv", "critic_obs_dim", "validate_env_output"]


@runtime_checkable
class MultiAgentVecEnv(Protocol):
    """A batch of N cooperative A-agent environments with automatic reset (see the module doc)."""

    obs_dim: int
    priv_dim: int
    act_dim: int
    num_envs: int
    num_agents: int

    def reset(self, seed: int | None = None) -> EnvOutput:
        """Start a new episode in every environment; ``seed`` makes the batch reproducible."""
        ...

    def step(self, actions: np.ndarray) -> EnvOutput:
        """Apply ``actions`` of shape (N, A, act_dim), float32 in [-1, 1], to every environment."""
        ...


def critic_obs_dim(env: MultiAgentVecEnv) -> int:
    """Size C of the critic input concat(o_i, o_j, p_i): 2 * obs_dim + priv_dim."""
    return 2 * env.obs_dim + env.priv_dim


def _check_array(name: str, value: object, shape: tuple[int, ...]) -> None:
    if not isinstance(value, np.ndarray):
        raise ValueError(f"EnvOutput.{name} must be a numpy array, got {type(value).__name__}")
    if value.shape != shape:
        raise ValueError(f"EnvOutput.{name} has shape {value.shape}, expected {shape}")
    if value.dtype != np.bool_ and not np.isfinite(value).all():
        raise ValueError(f"EnvOutput.{name} contains NaN or infinite values")


def validate_env_output(output: EnvOutput, env: MultiAgentVecEnv, *, after_step: bool) -> None:
    """Check shapes, finiteness and the done/truncated contract of ``output``; raise ValueError naming the field.

    ``after_step`` says whether ``output`` came from ``step`` (reward/done/truncated required) or ``reset``.
    """
    n, a = env.num_envs, env.num_agents
    c = critic_obs_dim(env)
    _check_array("obs", output.obs, (n, a, env.obs_dim))
    _check_array("priv", output.priv, (n, a, env.priv_dim))
    _check_array("critic_obs", output.critic_obs, (n, a, c))
    if not after_step:
        return
    _check_array("reward", output.reward, (n, a))
    _check_array("done", output.done, (n,))
    _check_array("truncated", output.truncated, (n,))
    assert output.done is not None and output.truncated is not None  # narrowed by the checks above
    if output.done.dtype != np.bool_ or output.truncated.dtype != np.bool_:
        raise ValueError("EnvOutput.done and EnvOutput.truncated must be bool arrays")
    if np.any(output.truncated & ~output.done):
        raise ValueError("EnvOutput.truncated is set where done is not: a truncated episode must also be done")
    if output.truncated.any():
        if FINAL_CRITIC_OBS_KEY not in output.info:
            raise ValueError(f"EnvOutput.info lacks '{FINAL_CRITIC_OBS_KEY}' although an episode was truncated")
        final = output.info[FINAL_CRITIC_OBS_KEY]
        if not isinstance(final, np.ndarray) or final.shape != (n, a, c):
            shape = getattr(final, "shape", None)
            raise ValueError(f"EnvOutput.info['{FINAL_CRITIC_OBS_KEY}'] has shape {shape}, expected {(n, a, c)}")
        if not np.isfinite(final[output.truncated]).all():
            raise ValueError(f"EnvOutput.info['{FINAL_CRITIC_OBS_KEY}'] of a truncated episode is not finite")
