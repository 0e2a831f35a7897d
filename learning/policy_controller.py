"""A trained policy as a :class:`~controllers.base.Controller` (for ``evaluate``, ``run`` and ``compare``).

The controller executes the actor deterministically: the command of robot i is the Gaussian's mean
``mu = tanh(...)``, in [-1, 1] by construction. The two robots are two rows of one batch through the shared
actor, each row reading only its own robot's observation (and, for PI actors, the object's privileged
information), so execution is decentralized as in the paper. A recurrent actor (DeReCo stage 3, the LSTM
baselines) keeps one state per robot, reset to zero at the start of each of its episodes.

Privileged information (MAPPO w PI, DeReCo's stage 1): the controller declares ``uses_priv = True`` and is
called as ``act(obs, priv=priv)`` with ``priv`` (N, 2, P), robot i's row p_i read by its own row of the batch.
Its one-hot part ranges over the training shapes; the environment gives an object outside them an all-zero
one-hot. As the paper does ("Because object IDs for unseen objects are not defined, we provide a random one-hot
vector"), such an episode gets a one-hot drawn uniformly from the training shapes at its start (seeded by
``seed``), the same for both robots, and kept for the whole episode. Mass, friction and extents are passed on as
they are.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from controllers.base import Controller
from hybrid_transport.config.scenario import Scenario
from hybrid_transport.config.schema import bounded, file_path
from hybrid_transport.kinematics.robot_model import ACT_DIM
from hybrid_transport.task.env import NUM_AGENTS
from learning.dereco.methods import METHODS, actor_from_spec
from learning.runs.checkpoints import load_checkpoint, resolve_policy_path


@dataclass(frozen=True)
class PolicyOptions:
    """Options of the ``policy`` controller, as a scenario's ``[controller] options`` gives them."""

    #: a policy checkpoint (.pt) or a run folder (its policy.pt); required to run the controller; in a scenario
    #: file a relative path is taken from the file's folder
    checkpoint: str = field(default="", metadata=file_path())
    #: seed of the random one-hot given to objects outside the training shapes
    seed: int = field(default=0, metadata=bounded(0, 2**32 - 1))
    #: the controller's name in the results (default: the method's label)
    name: str = ""


class PolicyController(Controller):
    """Deterministic execution of a trained actor (see the module doc)."""

    Options = PolicyOptions

    def __init__(self, checkpoint: dict[str, Any], *, seed: int = 0, name: str | None = None) -> None:
        for key in ("actor", "actor_spec", "one_hot_shapes", "method", "stage"):
            if key not in checkpoint:
                raise ValueError(f"checkpoint lacks '{key}': not a policy checkpoint")
        try:
            self.actor = actor_from_spec(checkpoint["actor_spec"])
            self.actor.load_state_dict(checkpoint["actor"])
        except (KeyError, TypeError, ValueError, RuntimeError) as error:  # load_state_dict: RuntimeError
            raise ValueError(
                f"the checkpoint's actor weights do not fit its actor_spec {dict(checkpoint['actor_spec'])!r} "
                f"(method {checkpoint['method']!r}): expected the weights of the actor that spec describes, as "
                f"training saves them ({type(error).__name__}: "
                f"{str(error).splitlines()[0] if str(error) else 'no detail'})"
            ) from None
        self.actor.eval()
        self.uses_priv = bool(checkpoint["actor_spec"]["uses_priv"])
        self.priv_dim = int(checkpoint["actor_spec"]["priv_dim"])
        self.one_hot_shapes = tuple(checkpoint["one_hot_shapes"])
        # what p describes (objects.privileged); checkpoints from before the descriptor mode are one-hot ones
        self.privileged = str(checkpoint.get("privileged", "one_hot"))
        self.method = str(checkpoint["method"])
        self.stage = str(checkpoint["stage"])
        self.name = name or policy_label(checkpoint)
        self._rng = np.random.default_rng(seed)
        self._num_envs = 0
        self._state = self.actor.initial_state(0)
        self._episode_one_hot = np.zeros((0, len(self.one_hot_shapes)), dtype=np.float32)

    @classmethod
    def from_checkpoint(cls, *, checkpoint: str | Path, scenario: Scenario | None = None, seed: int = 0,
                        name: str | None = None) -> PolicyController:
        """Load ``checkpoint`` (a file, or a run folder: its policy.pt); with ``scenario``, check that the
        scenario's privileged one-hot ranges over the shapes the policy was trained with."""
        controller = cls(load_checkpoint(resolve_policy_path(checkpoint)), seed=seed, name=name)
        if scenario is not None:
            controller.check_scenario(scenario)
        return controller

    @classmethod
    def from_scenario(cls, scenario: Scenario, options: PolicyOptions) -> PolicyController:
        """Load the checkpoint of validated ``options`` and check it against ``scenario``."""
        if not options.checkpoint:
            raise ValueError("needs the option 'checkpoint' (path to a trained policy)")
        return cls.from_checkpoint(checkpoint=options.checkpoint, scenario=scenario, seed=options.seed,
                                   name=options.name or None)

    def check_scenario(self, scenario: Scenario) -> None:
        """ValueError if the policy reads another kind of p than the scenario gives, or a privileged one-hot over
        other shapes than the scenario's."""
        if self.uses_priv and scenario.objects.privileged != self.privileged:
            raise ValueError(f"scenario '{scenario.name}' gives objects.privileged = "
                             f"'{scenario.objects.privileged}', the policy was trained with '{self.privileged}'")
        shapes = tuple(scenario.objects.one_hot_shapes)
        if self.uses_priv and self.privileged == "one_hot" and shapes != self.one_hot_shapes:
            raise ValueError(f"scenario '{scenario.name}' has objects.one_hot_shapes {list(shapes)}, the policy "
                             f"was trained with {list(self.one_hot_shapes)}")

    def reset(self, num_envs: int, mask: np.ndarray | None = None) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if num_envs != self._num_envs or mask is None:
            self._num_envs = num_envs
            self._state = self.actor.initial_state(num_envs * NUM_AGENTS)
            self._episode_one_hot = np.zeros((num_envs, len(self.one_hot_shapes)), dtype=np.float32)
            envs = np.arange(num_envs)
        else:
            mask = np.asarray(mask, dtype=bool)
            if mask.shape != (num_envs,):
                raise ValueError(f"mask must have shape ({num_envs},), got {mask.shape}")
            envs = np.flatnonzero(mask)
            self._state[torch.as_tensor(np.repeat(mask, NUM_AGENTS))] = 0.0
        self._episode_one_hot[envs] = 0.0
        self._episode_one_hot[envs, self._rng.integers(len(self.one_hot_shapes), size=len(envs))] = 1.0

    def policy_priv(self, priv: np.ndarray) -> np.ndarray:
        """``priv`` (N, 2, P) with the episode's random one-hot in the rows whose object is unseen (all-zero
        one-hot); both robots of an episode get the same one. A descriptor p passes as it is."""
        priv = np.array(priv, dtype=np.float32)
        if priv.shape != (self._num_envs, NUM_AGENTS, self.priv_dim):
            raise ValueError(f"priv must have shape (num_envs, {NUM_AGENTS}, priv_dim) = "
                             f"({self._num_envs}, {NUM_AGENTS}, {self.priv_dim}), got {priv.shape}")
        if self.privileged == "descriptor":
            return priv
        k = len(self.one_hot_shapes)
        unseen = ~priv[..., :k].any(axis=-1)  # (N, 2)
        episode_one_hot = np.broadcast_to(self._episode_one_hot[:, None, :], (self._num_envs, NUM_AGENTS, k))
        priv[unseen, :k] = episode_one_hot[unseen]
        return priv

    @torch.no_grad()
    def act(self, obs: np.ndarray, priv: np.ndarray | None = None) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        if self._num_envs == 0:
            raise RuntimeError("call reset(num_envs) before act()")
        if obs.shape != (self._num_envs, NUM_AGENTS, self.actor.obs_dim):
            raise ValueError(f"observations must be ({self._num_envs}, {NUM_AGENTS}, {self.actor.obs_dim}), "
                             f"got {obs.shape}")
        rows = self._num_envs * NUM_AGENTS
        priv_rows = None
        if self.uses_priv:
            if priv is None:
                raise ValueError(f"policy '{self.name}' reads privileged information: call act(obs, priv=priv)")
            priv_rows = torch.as_tensor(self.policy_priv(priv)).reshape(1, rows, -1)
        starts = torch.zeros(1, rows, dtype=torch.bool)
        mean, self._state = self.actor(torch.as_tensor(obs).reshape(1, rows, -1), priv_rows, self._state, starts)
        actions = mean[0].reshape(self._num_envs, NUM_AGENTS, ACT_DIM).double().numpy()
        return np.clip(actions, -1.0, 1.0)


def policy_label(checkpoint: dict[str, Any]) -> str:
    """A readable name: the method's label, with the stage for DeReCo's intermediate teacher."""
    label = METHODS[checkpoint["method"]].label if checkpoint["method"] in METHODS else str(checkpoint["method"])
    if checkpoint.get("stage") == "stage1":
        return f"{label} stage 1"
    return label
