"""Evaluation of a trained policy with the paper's protocol, as ``hybrid-transport evaluate`` and the sweep run it.

:func:`check_policy` loads a checkpoint and checks it against the evaluation scenario before anything runs: the
scenario's evaluation seeds unused in the checkpoint's training (:func:`seed_overlap`), the same one-hot shapes.
:func:`evaluate_checked` then runs per-object success over the scenario's trials and the failure types; with
``privilege`` (:data:`PRIVILEGE_MODES`) ``prior`` or ``contact``, a policy that reads privileged information is
given the prior E[p] instead of the true p, throughout or until a hand probes the object. The results name the
checkpoint relative to the repository and carry its provenance and the evaluation's own
(:mod:`hybrid_transport.provenance`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from hybrid_transport.config.scenario import Scenario

#: what ``evaluate --privilege`` gives a policy that reads p (:func:`evaluate_checked`)
PRIVILEGE_MODES = ("true", "prior", "contact")


def seed_overlap(scenario: Scenario, seed_ranges: Sequence[Sequence[int]]) -> list[int]:
    """The scenario's per-object evaluation seeds (see hybrid_transport.evaluation.episodes) inside a training range."""
    seeds = [scenario.evaluation.object_seed(index) for index in range(len(scenario.objects.names))]
    return [s for s in seeds if any(low <= s < high for low, high in seed_ranges)]


class CheckedPolicy(NamedTuple):
    """A policy checkpoint loaded and checked against a scenario (see :func:`check_policy`)."""

    path: Path
    state: dict[str, Any]
    label: str
    seed: int


def check_policy(checkpoint: str | Path, scenario: Scenario, *, name: str | None = None,
                 seed: int = 0) -> CheckedPolicy:
    """Load ``checkpoint`` and check it against ``scenario`` (evaluation seeds unused in training, the same
    one-hot shapes); ValueError saying what is wrong, before anything runs."""
    from learning.policy_controller import PolicyController
    from learning.runs.checkpoints import load_checkpoint, resolve_policy_path

    path = resolve_policy_path(checkpoint)
    state = load_checkpoint(path)
    overlap = seed_overlap(scenario, state.get("training_seed_ranges", []))
    if overlap:
        raise ValueError(f"evaluation seeds {overlap} of scenario '{scenario.name}' were used in training: "
                         "choose another evaluation.seed")
    try:
        probe = PolicyController(state, seed=seed, name=name)
    except ValueError as error:
        raise ValueError(f"checkpoint {path}: {error}") from None
    probe.check_scenario(scenario)
    return CheckedPolicy(path, state, probe.name, seed)


def scenario_prior(scenario: Scenario) -> np.ndarray:
    """E[p] over ``scenario``'s objects and ranges
    (:func:`learning.dereco.delayed_privilege.prior_privileged_information`)."""
    from hybrid_transport.task.env import TransportEnv
    from learning.dereco.delayed_privilege import prior_privileged_information

    with TransportEnv(scenario, num_envs=1) as env:
        return prior_privileged_information(env)


def evaluate_checked(policy: CheckedPolicy, scenario: Scenario, *, trials: int | None = None,
                     safety_filter: bool | None = None, privilege: str = "true", progress: bool = True,
                     command: Sequence[str] | None = None) -> dict:
    """Evaluate a checked policy on ``scenario``: the results document
    (:mod:`hybrid_transport.evaluation.results_document`) of one run of controller ``policy`` named by the policy's
    label, ``command`` its command line (None: not recorded). ``privilege``
    (:data:`PRIVILEGE_MODES`) is what a policy reading p is given: the true p, the scenario's prior E[p]
    (:class:`~learning.runs.held_out.FixedPrivController`) or the prior until a hand probes the object
    (:class:`~learning.runs.held_out.ContactRevealController`); ``progress``: the evaluation's progress bar."""
    from hybrid_transport.evaluation.episodes import evaluate
    from hybrid_transport.evaluation.results_document import results_document, run_entry
    from hybrid_transport.provenance import provenance, repo_relative
    from learning.policy_controller import PolicyController
    from learning.runs.held_out import ContactRevealController, FixedPrivController

    if privilege not in PRIVILEGE_MODES:
        raise ValueError(f"privilege must be one of {', '.join(PRIVILEGE_MODES)}, got {privilege!r}")
    if privilege != "true" and not policy.state["actor_spec"]["uses_priv"]:
        raise ValueError(f"privilege = {privilege!r} needs a policy that reads privileged information; "
                         f"{policy.label} reads none")
    prior = scenario_prior(scenario) if privilege != "true" else None

    def make() -> PolicyController:
        if privilege == "contact":
            return ContactRevealController(policy.state, prior, name=policy.label)
        if privilege == "prior":
            return FixedPrivController(policy.state, prior, name=policy.label)
        return PolicyController(policy.state, seed=policy.seed, name=policy.label)

    result = evaluate(scenario, make, trials=trials, safety_filter=safety_filter, description=policy.label,
                      progress=progress)
    state = policy.state
    result.update(checkpoint=repo_relative(policy.path), method=state["method"], stage=state["stage"],
                  env_steps=int(state.get("total_env_steps", state.get("env_steps", 0))),
                  safety_filter=scenario.safety_filter.enabled if safety_filter is None else safety_filter,
                  command_filters=scenario.command_filters.enabled, privilege=privilege,
                  checkpoint_provenance=state.get("provenance"),
                  provenance=provenance(scenario_file=scenario.source or None))
    return results_document(scenario, [run_entry("policy", result, policy.label)], command)


def evaluate_policy(checkpoint: str | Path, scenario: Scenario, *, trials: int | None = None,
                    name: str | None = None, seed: int = 0, safety_filter: bool | None = None,
                    privilege: str = "true") -> dict:
    """Evaluate a policy checkpoint on ``scenario``: :func:`check_policy`, then :func:`evaluate_checked`."""
    policy = check_policy(checkpoint, scenario, name=name, seed=seed)
    return evaluate_checked(policy, scenario, trials=trials, safety_filter=safety_filter, privilege=privilege)
