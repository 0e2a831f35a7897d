"""The six trained methods of the paper's comparison (Experiment section, "Compared Methods").

Each method is a choice of what the actor and the critic read; the networks themselves are those of
:mod:`learning.ppo.networks` (one actor and one critic, shared by the two robots: see that module for why)::

    method              label                  actor reads               critic reads
    mappo_wo_pi         MAPPO w/o PI           o_i (FC encoder)          (o_i, o_j)
    mappo_wo_pi_lstm    MAPPO w/o PI + LSTM    o_1..o_t (LSTM encoder)   (o_i, o_j)
    mappo_wo_ae         MAPPO w/o AE           o_i (FC encoder)          (o_i, o_j, p)
    mappo_wo_ae_lstm    MAPPO w/o AE + LSTM    o_1..o_t (LSTM encoder)   (o_i, o_j, p)
    mappo_w_pi          MAPPO w PI             (o_i, p) (FC encoder)     (o_i, o_j, p)
    dereco              DeReCo                 stage 1: (o_i, p) as MAPPO w PI; deployed (stage 3): o_1..o_t
                                               through the frozen stage-2 LSTM encoder; critic (o_i, o_j, p)

The five baselines are trained end to end by one MAPPO run; DeReCo by the three stages of
:mod:`learning.dereco.stages`, whose stage 1 *is* MAPPO w PI.

An actor is rebuilt from a checkpoint through its *actor spec*, a plain dict (weights_only-loadable) with
``obs_dim``, ``priv_dim``, ``act_dim``, ``uses_priv`` and ``recurrent``, and optionally ``normalize_inputs`` and
``privileged_readout`` (both False when absent, as in the checkpoints written before they existed).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the method table is read by the CLI's parser, which should not have to import torch
    from learning.ppo.env_protocol import MultiAgentVecEnv
    from learning.ppo.networks import Actor, Critic


@dataclass(frozen=True)
class MethodSpec:
    """What one method's actor and critic read (see the module table)."""

    name: str
    label: str
    actor_uses_priv: bool
    actor_recurrent: bool
    critic_uses_priv: bool
    staged: bool = False  # trained by the three DeReCo stages rather than one MAPPO run


METHODS: dict[str, MethodSpec] = {
    spec.name: spec
    for spec in (
        MethodSpec("dereco", "DeReCo", actor_uses_priv=False, actor_recurrent=True, critic_uses_priv=True,
                   staged=True),
        MethodSpec("mappo_wo_pi", "MAPPO w/o PI", actor_uses_priv=False, actor_recurrent=False,
                   critic_uses_priv=False),
        MethodSpec("mappo_wo_pi_lstm", "MAPPO w/o PI + LSTM", actor_uses_priv=False, actor_recurrent=True,
                   critic_uses_priv=False),
        MethodSpec("mappo_wo_ae", "MAPPO w/o AE", actor_uses_priv=False, actor_recurrent=False,
                   critic_uses_priv=True),
        MethodSpec("mappo_wo_ae_lstm", "MAPPO w/o AE + LSTM", actor_uses_priv=False, actor_recurrent=True,
                   critic_uses_priv=True),
        MethodSpec("mappo_w_pi", "MAPPO w PI", actor_uses_priv=True, actor_recurrent=False, critic_uses_priv=True),
    )
}
#: DeReCo's stage 1 trains exactly this method's networks
STAGE1_METHOD = "mappo_w_pi"


def get_method(name: str) -> MethodSpec:
    """The method called ``name``; ValueError listing the known ones otherwise."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; known: {', '.join(METHODS)}")
    return METHODS[name]


def actor_spec(env: MultiAgentVecEnv, *, uses_priv: bool, recurrent: bool, normalize_inputs: bool = False,
               privileged_readout: bool = False) -> dict[str, Any]:
    """The plain-dict description from which :func:`actor_from_spec` rebuilds an actor for ``env``."""
    return {"obs_dim": env.obs_dim, "priv_dim": env.priv_dim, "act_dim": env.act_dim, "uses_priv": uses_priv,
            "recurrent": recurrent, "normalize_inputs": normalize_inputs, "privileged_readout": privileged_readout}


def actor_from_spec(spec: dict[str, Any], *, init_log_std: float = 0.0) -> Actor:
    """A freshly initialized actor of the architecture ``spec`` describes (load weights into it afterwards)."""
    from learning.ppo.networks import build_actor

    missing = {"obs_dim", "priv_dim", "act_dim", "uses_priv", "recurrent"} - set(spec)
    if missing:
        raise ValueError(f"actor spec lacks {', '.join(sorted(missing))}")
    return build_actor(int(spec["obs_dim"]), int(spec["priv_dim"]), int(spec["act_dim"]),
                       uses_priv=bool(spec["uses_priv"]), recurrent=bool(spec["recurrent"]),
                       init_log_std=init_log_std, normalize_inputs=bool(spec.get("normalize_inputs", False)),
                       privileged_readout=bool(spec.get("privileged_readout", False)))


def build_networks(
    method: MethodSpec, env: MultiAgentVecEnv, *, init_log_std: float = 0.0, normalize_inputs: bool = False
) -> tuple[Actor, Critic, dict[str, Any]]:
    """Actor (its log-std starting at ``init_log_std``), critic and actor spec that one end-to-end MAPPO run of
    ``method`` trains on ``env``; with ``normalize_inputs`` both standardize their inputs.

    For DeReCo these are the stage-1 networks (those of MAPPO w PI); stage 3 builds its actor from them.
    """
    from learning.ppo.networks import build_critic

    trained = get_method(STAGE1_METHOD) if method.staged else method
    spec = actor_spec(env, uses_priv=trained.actor_uses_priv, recurrent=trained.actor_recurrent,
                      normalize_inputs=normalize_inputs)
    actor = actor_from_spec(spec, init_log_std=init_log_std)
    critic = build_critic(env.obs_dim, env.priv_dim, uses_priv=trained.critic_uses_priv,
                          normalize_inputs=normalize_inputs)
    return actor, critic, spec
