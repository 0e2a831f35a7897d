"""Deterministic evaluation of a policy on held-out seeds of its training scenario, during and after training.

The training scenario is evaluated as ``hybrid-transport evaluate`` does (:func:`hybrid_transport.evaluation.episodes.
evaluate`: every object of the scenario, ``trials`` episodes each, paired seeds), with its ``evaluation.seed``
replaced by one of the run's held-out seeds (:mod:`learning.runs.seeds`), which no training episode uses. The
summary is the success rate over all episodes (objects weigh alike: each has ``trials`` episodes) and the mean
final object-to-goal distance, which breaks ties between equally successful checkpoints.

:class:`FixedPrivController` runs a policy that reads privileged information with a fixed vector in its place:
with the mean p over the training objects it is the teacher that knows nothing about the object, the measure of
what the information is worth. :class:`ContactRevealController` gives it the fixed vector only until a hand first
probes the object (:mod:`hybrid_transport.task.informative_contact`), then the true p: the teacher that knows what its
student could know at best, since the observations tell the objects apart from that step on.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from hybrid_transport.config.scenario import Scenario
from hybrid_transport.evaluation.episodes import evaluate
from hybrid_transport.task.env import NUM_AGENTS
from learning.policy_controller import PolicyController
from learning.runs.seeds import max_objects_per_evaluation


def held_out_scenario(scenario: Scenario, seed: int, trials: int) -> Scenario:
    """``scenario`` evaluated from ``seed`` with ``trials`` episodes per object."""
    if len(scenario.objects.names) > max_objects_per_evaluation():
        raise ValueError(f"held-out evaluation takes at most {max_objects_per_evaluation()} objects, scenario "
                         f"'{scenario.name}' has {len(scenario.objects.names)}")
    evaluation = dataclasses.replace(scenario.evaluation, seed=seed, trials=trials)
    return scenario.replace(evaluation=evaluation)


class FixedPrivController(PolicyController):
    """A policy reading privileged information, given ``priv`` (P,), the same for both robots, or (A, P), one per
    robot, in every episode instead of the true one."""

    def __init__(self, checkpoint: dict[str, Any], priv: np.ndarray, *, name: str | None = None) -> None:
        super().__init__(checkpoint, name=name)
        if not self.uses_priv:
            raise ValueError("FixedPrivController needs a policy that reads privileged information")
        self.fixed_priv = np.broadcast_to(np.asarray(priv, dtype=np.float32), (NUM_AGENTS, self.priv_dim)).copy()

    def policy_priv(self, priv: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.fixed_priv, (self._num_envs, NUM_AGENTS, self.priv_dim)).copy()


class ContactRevealController(FixedPrivController):
    """A policy reading privileged information, given ``priv`` ((P,) or (A, P)) until either hand of its episode
    probes the object, each robot's true p_i from then on (module doc)."""

    uses_probe_events = True

    def __init__(self, checkpoint: dict[str, Any], priv: np.ndarray, *, name: str | None = None) -> None:
        super().__init__(checkpoint, priv, name=name)
        self._revealed = np.zeros(0, dtype=bool)  # per environment: a hand has probed this episode's object

    def reset(self, num_envs: int, mask: np.ndarray | None = None) -> None:
        super().reset(num_envs, mask)
        if mask is None or len(self._revealed) != num_envs:
            self._revealed = np.zeros(num_envs, dtype=bool)
        else:
            self._revealed[np.asarray(mask, dtype=bool)] = False

    def see_probe_events(self, probes: np.ndarray) -> None:
        """``probes`` (N, 2): where a hand probes the object this step (the evaluation loop calls this)."""
        self._revealed |= np.asarray(probes, dtype=bool).any(axis=1)

    def policy_priv(self, priv: np.ndarray) -> np.ndarray:
        true_priv = PolicyController.policy_priv(self, priv)
        return np.where(self._revealed[:, None, None], true_priv, super().policy_priv(priv))


def summarize_success(result: dict) -> dict[str, Any]:
    """``success`` (all episodes), ``final_error_m`` (mean) and per-object success of an evaluate() result."""
    episodes = [e for o in result["objects"].values() for e in o["episodes"]]
    return {
        "success": float(np.mean([e["outcome"] == "success" for e in episodes])),
        "final_error_m": float(np.mean([e["final_error_m"] for e in episodes])),
        "per_object": {name: o["success_rate"] for name, o in result["objects"].items()},
        "episodes": len(episodes),
    }


def evaluate_held_out(scenario: Scenario, state: dict[str, Any], *, seed: int, trials: int,
                      fixed_priv: np.ndarray | None = None, reveal_on_contact: bool = False,
                      label: str = "held-out") -> dict[str, Any]:
    """Evaluate the policy checkpoint dict ``state`` (:func:`summarize_success` plus the full ``result``); with
    ``fixed_priv``, given that p instead of the true one, until a hand probes the object if ``reveal_on_contact``."""
    scenario = held_out_scenario(scenario, seed, trials)
    if reveal_on_contact and fixed_priv is None:
        raise ValueError("reveal_on_contact needs fixed_priv, the p shown until the reveal")

    def make() -> PolicyController:
        if reveal_on_contact:
            return ContactRevealController(state, fixed_priv, name=label)
        if fixed_priv is not None:
            return FixedPrivController(state, fixed_priv, name=label)
        return PolicyController(state, name=label)

    result = evaluate(scenario, make, description=label, progress=False)
    return {**summarize_success(result), "seed": seed, "trials_per_object": trials, "result": result}


def better(candidate: dict[str, Any], incumbent: dict[str, Any] | None) -> bool:
    """Whether a held-out summary beats another: higher success, or equal success and lower final error."""
    if incumbent is None:
        return True
    if candidate["success"] != incumbent["success"]:
        return candidate["success"] > incumbent["success"]
    return candidate["final_error_m"] < incumbent["final_error_m"]
