"""Training start states taken along a model-based controller's successful episodes.

Why: the transport task rewards lifting and carrying only after both robots have reached, closed and
squeezed at the same time; a policy exploring from the home pose rarely gets there, and when it does, its
exploration noise shakes the grasp loose (``hybrid-transport bench noise`` measures how little executed
noise the scripted controller's grasp tolerates). Starting part of the training episodes from states of a
successful demonstration (Nair et al., 2018; Salimans and Chen, 2018: "learning from a single
demonstration" by resetting to its states) lets the policy practise the later phases, lift and carry,
from the first iteration, and the values learned there reach back to the earlier phases. Only the start
distribution of training changes: the policy is still trained by MAPPO from its own experience, no action
of the expert is imitated, and evaluation starts every episode from the scene's initial state.

:func:`record_expert_starts` runs ``expert`` (the experiment's ``expert_starts.expert``: by default the
object-aware ``oracle``, since the blind scripted controller cannot hold the board and would leave that object
without start states; or the ``adaptive`` controller, whose probe-and-regrasp episodes pass through the states of a
robot that acts on the prior until contact) on ``episodes`` episodes of the scenario, driven as evaluation drives it
(:func:`~hybrid_transport.evaluation.episodes.controller_commands`: the applied previous command and the probe
events for the controllers that declare them), snapshots every environment every ``every`` control steps
(:meth:`TransportEnv.snapshot`) and keeps the snapshots of the episodes that ended in success.

With ``after_probe_steps = K > 0`` it snapshots instead at every control step of the ``K`` that follow the
episode's first probe of the object (:attr:`TransportEnv.episode_probed`; the probe's own step first): the moments
when a robot that acted on the prior learns what it holds, and must recover from where the prior sent it (on the
board's top, past a short object's end). Why: the second procedural recipe's teacher, under contact reveal, landed
both hands on the board's top where the prior sends them (0.24 m from its centre, the handles at 0.35) and stayed
there for 40 and more control steps with the board's descriptor shown (8 episodes,
``checkpoints/procedural/README.md``); start states spread along whole episodes hold few such moments.
"""

from __future__ import annotations

import numpy as np

from controllers.base import Controller
from hybrid_transport.config.scenario import Scenario
from hybrid_transport.evaluation.episodes import controller_commands, tell_object_knowledge
from hybrid_transport.task.env import EpisodeSnapshot, TransportEnv


def record_expert_starts(
    scenario: Scenario,
    expert: Controller,
    episodes: int,
    seed: int,
    *,
    every: int = 10,
    after_probe_steps: int = 0,
    num_envs: int | None = None,
) -> tuple[list[EpisodeSnapshot], dict[str, float]]:
    """Snapshots along ``expert``'s successful episodes (module doc) and statistics: ``episodes`` run,
    ``success`` (their success rate), ``snapshots`` kept."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    if after_probe_steps < 0:
        raise ValueError(f"after_probe_steps must be >= 0, got {after_probe_steps}")
    n = min(episodes, num_envs if num_envs is not None else scenario.sim.num_envs)
    kept: list[EpisodeSnapshot] = []
    successes = 0
    finished = 0
    with TransportEnv(scenario, num_envs=n) as env:
        output = env.reset(seed=seed)
        expert.reset(n)
        tell_object_knowledge(expert, env, None)
        running: list[list[EpisodeSnapshot]] = [[] for _ in range(n)]
        counted = np.ones(n, dtype=bool)  # episodes started beyond `episodes` are run out but not counted
        started = n
        elapsed = np.zeros(n, dtype=np.int64)  # control steps into each environment's episode
        since_probe = np.full(n, -1, dtype=np.int64)  # control steps since the episode's first probe; -1: none yet
        while finished < episodes:
            output = env.step(np.asarray(controller_commands(expert, output)))
            assert output.done is not None and output.info is not None
            elapsed += 1
            since_probe = np.where(env.episode_probed, since_probe + 1, -1)  # 0 at the first probe's step
            if after_probe_steps > 0:
                due = (since_probe >= 0) & (since_probe < after_probe_steps)
            else:
                due = elapsed % every == 0
            for k in np.flatnonzero(~output.done & counted & due):
                running[k].append(env.snapshot(k))
            for k in np.flatnonzero(output.done):
                if counted[k]:
                    finished += 1
                    if output.info["success"][k]:
                        successes += 1
                        kept.extend(running[k])
                running[k] = []
                elapsed[k] = 0
                since_probe[k] = -1
                counted[k] = started < episodes
                started += 1
            if output.done.any():
                expert.reset(n, output.done)
                tell_object_knowledge(expert, env, output.done)
    stats = {"episodes": float(episodes), "success": successes / episodes, "snapshots": float(len(kept))}
    return kept, stats
