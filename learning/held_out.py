"""Deterministic evaluation of a policy on held-out seeds of its training scenario, during and after training.

The training scenario is evaluated as ``hybrid-transport evaluate`` does (:func:`hybrid_transport.evaluation.
evaluate`: every object of the scenario, ``trials`` episodes each, paired seeds), with its ``evaluation.seed``
replaced by one of the run's held-out seeds (:mod:`learning.seeds`), which no training episode uses. The
summary is the success rate over all episodes (objects weigh alike: each has ``trials`` episodes) and the mean
final object-to-goal distance, which breaks ties between equally successful checkpoints.

:class:`FixedPrivController` runs a policy that reads privileged information with a fixed vector in its place:
with the mean p over the training objects it is the teacher that knows nothing about the object, the measure of
what the information is worth.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from hybrid_transport.evaluation import evaluate
from hybrid_transport.scenario import Scenario
from learning.policy_controller import PolicyController
from learning.seeds import max_objects_per_evaluation


def held_out_scenario(scenario: Scenario, seed: int, trials: int) -> Scenario:
    """``scenario`` evaluated from ``seed`` with ``trials`` episodes per object."""
    if len(scenario.objects.names) > max_objects_per_evaluation():
        raise ValueError(f"held-out evaluation takes at most {max_objects_per_evaluation()} objects, scenario "
                         f"'{scenario.name}' has {len(scenario.objects.names)}")
    evaluation = dataclasses.replace(scenario.evaluation, seed=seed, trials=trials)
    return scenario.replace(evaluation=evaluation)


class FixedPrivController(PolicyController):
    """A policy reading privileged information, given ``priv`` (P,) in every episode instead of the true one."""

    def __init__(self, checkpoint: dict[str, Any], priv: np.ndarray, *, name: str | None = None) -> None:
        super().__init__(checkpoint, name=name)
        if not self.uses_priv:
            raise ValueError("FixedPrivController needs a policy that reads privileged information")
        self.fixed_priv = np.asarray(priv, dtype=np.float32).reshape(self.priv_dim)

    def policy_priv(self, priv: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.fixed_priv, (self._num_envs, self.priv_dim)).copy()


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
                      fixed_priv: np.ndarray | None = None, label: str = "held-out") -> dict[str, Any]:
    """Evaluate the policy checkpoint dict ``state`` (:func:`summarize_success` plus the full ``result``)."""
    scenario = held_out_scenario(scenario, seed, trials)

    def make() -> PolicyController:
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
