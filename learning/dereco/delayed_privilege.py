"""A teacher that meets the student's ignorance: privileged information withheld from the actor at first.

Why: the stage-3 student acts on its encoder's estimate of p, and on the object-adaptive task the 27-D
observation tells the objects apart only once the hands touch them. Until then the best any encoder can say is
what the prior says; a teacher that always knew p has never acted on that, and has never had to recover from a
grasp chosen without it. Measured on `checkpoints/ablations/dereco_seed0_no_dagger` (150 held-out episodes):
the teacher succeeds in 0.967 with the true p, in 0.333 with the mean p (the bar only), and the student behaves
exactly like the mean-p teacher, before and after fine-tuning.

What this wrapper does: in a share ``fraction`` of the episodes, drawn when the episode starts, the actor's
privileged input is the prior mean p_bar until a reveal step ``k``, then the episode's true p (the environment's
``priv`` (N, A, P) holds one p_i per robot; the rule hides and reveals both rows of an environment together,
each robot then seeing its own p_i):

    p_seen_t = p_bar    for t < k,        p_seen_t = p_i    for t >= k,

so the teacher learns to act under the prior (where to try a grasp when the object is unknown) and to change its
mind when the information arrives, possibly after a failed grasp: the behaviour a student whose encoder learns
the object from contact needs. Two rules draw ``k`` (``reveal``):

* ``"random"``: ``k ~ U{1, ..., max_steps}``. The teacher learns that p comes within ``max_steps`` whatever it
  does. Measured on seed 0 (``checkpoints/ablations/dereco_seed0_random_reveal``, 150 held-out episodes): given
  the prior until its hands probe the object and the true p after, it succeeds in 0.547 (cylinder 0.00), no better
  than with the mean p (0.553): it never learned to act on information that arrives at contact;
* ``"contact"``: ``k`` is the first step at which either robot's hand probes the object
  (``info["hand_probes_object"]``, :mod:`hybrid_transport.task.informative_contact`): the step from which the
  student's own observations can tell the objects apart. Waiting never brings p; a grasp tried under the prior
  does, as it brings the student its evidence. ``max_steps`` is not used. (Per environment: both robots' actors
  get p when either hand probes; in the scripted and oracle episodes both hands probe at the same step.)
  An episode that starts from an expert's snapshot taken after a hand had probed the object
  (:attr:`~hybrid_transport.task.env.TransportEnv.episode_probed`) starts with p shown: a student there would
  have its evidence in memory. Before this rule such episodes started hidden, so the second procedural recipe's
  teacher (``checkpoints/procedural/sweep/dereco_seed0``) practised the adaptive controller's regrasps along the
  board's top towards its handles with the prior, not the board, in its input; it held the board in 0.75 of 16
  episodes with the true p and in 0.02 of 50 under contact reveal.
  Measured by continuing that random-reveal teacher 1.5 M steps this way
  (``checkpoints/ablations/dereco_seed0_contact_teacher``): the same evaluation rose to 0.713 and the final
  student from 0.640 to 0.753.

The critic's input (``critic_obs``, built by the environment) keeps the true p:
the value is a function of the true state. Rewards, observations and episode ends are untouched.

The prior p_bar is the expectation of p over the training scenario's sampling, one per robot: objects as the
scenario draws them (the one-hot's mean and the mean extents, or the mean descriptor over the objects and the
family's pool), mass and friction at the middle of their uniform ranges (:func:`prior_privileged_information`).

Episode draws come from a generator seeded by the reset seed, so a run is reproducible and a resumed run
(which resets with the next iteration's seed) draws afresh.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from hybrid_transport.task.env import TransportEnv
from hybrid_transport.task.env_api import EnvOutput

#: how the reveal step is drawn (module doc)
REVEAL_RULES = ("random", "contact")


def prior_privileged_information(env: TransportEnv) -> np.ndarray:
    """E[p] of each robot (A, P) under the scenario's sampling, laid out like the environment's p (module doc;
    :meth:`TransportEnv.prior_privileged_information`)."""
    return env.prior_privileged_information()


class DelayedPrivilege:
    """Wraps a batched environment (a :class:`~learning.runs.training_log.RolloutMonitor` of a TransportEnv) and
    withholds p from the actor at the start of some episodes (module doc). Everything else passes through."""

    def __init__(self, env: Any, transport_env: TransportEnv, *, fraction: float, max_steps: int,
                 reveal: str = "random") -> None:
        if reveal not in REVEAL_RULES:
            raise ValueError(f"delayed privilege reveal must be one of {', '.join(REVEAL_RULES)}, got {reveal!r}")
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"delayed privilege fraction must be in [0, 1], got {fraction}")
        if max_steps < 1:
            raise ValueError(f"delayed privilege max_steps must be at least 1, got {max_steps}")
        self.env = env
        self.transport_env = transport_env
        self.fraction, self.max_steps, self.reveal = fraction, max_steps, reveal
        self.prior = prior_privileged_information(transport_env)
        if self.prior.shape != (env.num_agents, env.priv_dim):
            raise ValueError(f"prior p has shape {self.prior.shape}, the environment's p ({env.num_agents}, "
                             f"{env.priv_dim})")
        self.num_envs = env.num_envs
        self._reveal_step = np.zeros(self.num_envs, dtype=np.int64)  # first step at which p is seen ("random")
        self._revealed = np.ones(self.num_envs, dtype=bool)  # a hand has probed the object ("contact")
        self._step = np.zeros(self.num_envs, dtype=np.int64)
        self._rng = np.random.default_rng(0)

    def __getattr__(self, name: str) -> Any:  # obs_dim, priv_dim, pop(), ... of the wrapped environment
        return getattr(self.env, name)

    def _draw(self, mask: np.ndarray) -> None:
        count = int(mask.sum())
        delayed = self._rng.random(count) < self.fraction
        steps = self._rng.integers(1, self.max_steps + 1, size=count)
        self._reveal_step[mask] = np.where(delayed, steps, 0)
        self._revealed[mask] = ~delayed | self.transport_env.episode_probed[mask]
        self._step[mask] = 0

    def _shown(self, output: EnvOutput) -> EnvOutput:
        if self.reveal == "contact":
            hidden = ~self._revealed
        else:
            hidden = self._step < self._reveal_step
        priv = np.where(hidden[:, None, None], self.prior[None], output.priv).astype(np.float32)
        return dataclasses.replace(output, priv=priv)

    def reset(self, seed: int | None = None) -> EnvOutput:
        self._rng = np.random.default_rng(seed)
        output = self.env.reset(seed=seed)
        self._draw(np.ones(self.num_envs, dtype=bool))
        return self._shown(output)

    def step(self, actions: np.ndarray) -> EnvOutput:
        output = self.env.step(actions)
        self._step += 1
        assert output.done is not None
        if self.reveal == "contact":  # the step's probe belongs to the episode that made it, not to the next one
            self._revealed |= output.info["hand_probes_object"].any(axis=1) & ~output.done
        if output.done.any():  # the output's obs and p of a done environment are its next episode's first
            self._draw(output.done)
        return self._shown(output)
