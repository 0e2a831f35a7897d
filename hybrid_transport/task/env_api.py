"""What a batched two-agent environment returns: the contract between environments and learners.

Shapes (N environments, A = 2 agents):

- ``obs``        (N, A, obs_dim): local observation o_i of each agent (27-D in the transport task);
- ``priv``       (N, A, priv_dim): privileged object information p_i of each agent, as agent i is given it
  (TransportEnv gives both agents of an environment the same vector);
- ``critic_obs`` (N, A, 2 * obs_dim + priv_dim): the centralized critic's input of agent i, concat(o_i, o_j, p_i).

After ``step`` the output also carries

- ``reward``    (N, A): reward r_i of each agent for the step just taken;
- ``done``      (N,) bool: the episode of env k ended at this step, for any reason (termination or time limit);
- ``truncated`` (N,) bool: the episode ended because of the time limit; ``truncated`` implies ``done``, and
  ``done & ~truncated`` is a true termination (the value of what follows is zero);
- ``info``      dict of (N, ...) arrays. Environments reset themselves: where ``done[k]`` the returned
  ``obs/priv/critic_obs`` of env k are the first ones of its next episode, and ``info["final_critic_obs"]``
  (N, A, C) holds the last critic input of the finished episode, from which a truncated episode is bootstrapped;
  ``info["final_state"]`` (N, S) its last MuJoCo full-physics state (what a video renders as its last frame).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from hybrid_transport.sim.object_catalog import ObjectSpec

FINAL_CRITIC_OBS_KEY = "final_critic_obs"
FINAL_STATE_KEY = "final_state"


@dataclass(frozen=True)
class EnvOutput:
    """What ``reset`` and ``step`` return (shapes in the module doc); reward/done/truncated are None after reset."""

    obs: np.ndarray
    priv: np.ndarray
    critic_obs: np.ndarray
    reward: np.ndarray | None = None
    done: np.ndarray | None = None
    truncated: np.ndarray | None = None
    info: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class ObjectKnowledge:
    """The ground truth of one environment's episode object, for object-aware controllers (the ``oracle``).

    ``spec`` is its catalog entry (pieces, grasp points); ``grasp_points_view`` (2, 3) robot a's grasp point
    in the object frame as robot a's observation turns it (the frame its local view uses);
    ``center_of_mass`` (3,) in the object frame; ``mass`` (kg) and ``friction`` as sampled for the episode.
    Learned policies never see it; they get the privileged vector ``priv`` at most.
    """

    spec: ObjectSpec
    grasp_points_view: np.ndarray
    center_of_mass: np.ndarray
    mass: float
    friction: float
