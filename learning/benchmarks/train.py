"""Training throughput, and where an iteration's time goes, with the settings of an experiment file.

Times ``--iterations`` MAPPO iterations (after one warm-up iteration) as a training run of ``--experiment``
(default ``scenarios/experiments/dereco.toml``, the configuration of Table I) makes them: its scenario, number of
environments (``budget.num_envs``), ``[mappo]`` settings, the networks of ``--method`` as
:func:`learning.dereco.methods.build_networks` builds them with ``[model]``'s initial log-std and input
normalization, and ``TRAIN_TORCH_THREADS`` torch threads, with the experiment's expert starts: a share
``expert_starts.fraction`` of the episodes starts from states along successful oracle episodes (contact-rich: the
robots already grasping or carrying, so their physics and safety filter cost more than a start at the table);
``--expert-start-episodes`` oracle episodes are recorded for them (fewer than a run's ``expert_starts.episodes``,
to keep the benchmark short; 0 leaves them out). Left out: DeReCo stage 1's delayed privileged information and the
held-out evaluations (a run's ``held_out_time_s`` column logs those).

Which policy collects the rollouts matters as much as the code: the physics of a step costs about three times more
when the robots press their fingers and palms on the table and grip the object (measured with Table I's MAPPO w/o
AE seed-0 policy: 20 to 24 contacts and 70 to 80 constraint rows per environment around the grasp, against 2 and
13 for random commands), and a training run spends nearly all of its iterations with an actor that has learned to
do so. By default (``--actor-from table1``) the actor therefore starts from Table I's seed-0 policy of ``--method``
(``checkpoints/table1/<method>_seed0/policy.pt``), so that the figures are those of the states a run trains in;
``--actor-from none`` times a freshly initialized actor (the first iterations of a run), and a path times any
checkpoint of the same method.

The split of an iteration, in seconds per iteration and as shares of it, is measured by wrapping the calls the
trainer makes (no timer in the trainer's own code):

    physics           the environment's ``mujoco.rollout`` call inside ``env.step``
    safety_filter     ``env.safety.filter_batch`` inside ``env.step``
    env_bookkeeping   ``env.step`` minus the two: commands, observations, rewards, resets
    policy_inference  the actor's and the critic's forward passes during ``collect_rollout`` (every step's actions,
                      then the rollout's values at once)
    buffer            the rest of ``collect_rollout``: storing each step in the buffer, sampling the actions,
                      converting arrays to tensors, GAE
    update            ``MAPPOTrainer.update``: the PPO epochs, the KL replay, the input-normalization update

so that they sum to the iteration. Inside the update, ``update_actor_steps_s`` and ``update_critic_steps_s`` are
the two networks' minibatch steps summed over the epochs; the critic's run on a second thread
(learning/ppo/mappo.py, "Cost"), so with a free core their sum exceeds the update's time.

Beside the figures, in the same run: the calibration workloads of :mod:`hybrid_transport.benchmarks.calibration`
(``mujoco.rollout`` alone on the training environment, the physics ceiling; one reference QP solve), the MAPPO
reference settings (rollout 200, 15 epochs, 1 minibatch, no input normalization unless the actor is loaded, which
keeps its own) and the environment alone stepping smoothed random actions: the ceiling that training approaches as
its own costs go to zero.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hybrid_transport.benchmarks.calibration import raw_rollout_steps_per_s, reference_qp_solve_us
from hybrid_transport.cli.options import int_in
from hybrid_transport.machine_limits import max_envs
from hybrid_transport.paths import data_root, scenarios_dir
from hybrid_transport.task.env import TransportEnv
from learning.dereco.methods import METHODS, build_networks, get_method
from learning.ppo.mappo import MAPPOConfig, MAPPOTrainer
from learning.runs.checkpoints import POLICY, load_checkpoint, resolve_policy_path
from learning.runs.experiment import TRAIN_TORCH_THREADS, Experiment, load_experiment

#: the settings that differ from the reference and set the cost of an iteration
COST_SETTINGS = ("rollout_length", "ppo_epochs", "num_minibatches")
SPLIT = ("physics", "safety_filter", "env_bookkeeping", "policy_inference", "buffer", "update")

NAME = "train"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--experiment", default=str(scenarios_dir() / "experiments" / "dereco.toml"))
    parser.add_argument("--method", default="mappo_w_pi", choices=list(METHODS))
    parser.add_argument("--num-envs", type=int_in(1, max_envs()), default=None,
                        help="parallel envs (default: the experiment's)")
    parser.add_argument("--iterations", type=int_in(1, 100_000), default=3, help="timed iterations per setting")
    parser.add_argument("--no-reference", action="store_true", help="skip the reference MAPPO settings")
    parser.add_argument("--expert-start-episodes", type=int_in(0, 100_000), default=16,
                        help="oracle episodes recorded for the expert starts (0: none)")
    parser.add_argument("--actor-from", default="table1",
                        help="the actor that collects: 'table1' (Table I's seed-0 policy of --method), 'none' (a fresh "
                             "actor) or a policy checkpoint of the same method (default: %(default)s)")


def trained_actor_state(actor_from: str, method: str) -> tuple[dict[str, Any] | None, str]:
    """The actor weights ``--actor-from`` names for ``method`` (None for 'none') and the checkpoint's path."""
    if actor_from == "none":
        return None, "none"
    path = Path(data_root() / "checkpoints" / "table1" / f"{method}_seed0" / POLICY) if actor_from == "table1" \
        else resolve_policy_path(actor_from)
    if not path.is_file():
        raise ValueError(f"--actor-from {actor_from}: no policy checkpoint at {path}; pass a checkpoint of method "
                         f"'{method}' or 'none' for a fresh actor")
    checkpoint = load_checkpoint(path)
    if checkpoint["method"] != method:
        raise ValueError(f"--actor-from {actor_from}: {path} is a '{checkpoint['method']}' policy, the benchmark "
                         f"trains '{method}' (--method)")
    return checkpoint["actor"], str(path)


class CallTimer:
    """Seconds spent in wrapped calls, accumulated by key; :meth:`restore` puts the original callables back."""

    def __init__(self) -> None:
        self.seconds: defaultdict[str, float] = defaultdict(float)
        self.collecting = False  # inside collect_rollout (the forward passes are counted only there)
        self._undo: list[tuple[Any, str, Any]] = []

    def timed(self, call: Callable[..., Any], key: str, *, only_collecting: bool = False) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            if only_collecting and not self.collecting:
                return call(*args, **kwargs)
            begin = time.perf_counter()
            try:
                return call(*args, **kwargs)
            finally:
                self.seconds[key] += time.perf_counter() - begin

        return wrapper

    def replace(self, owner: Any, name: str, value: Any) -> None:
        """Set ``owner.name`` (an instance attribute, shadowing a method) until :meth:`restore`."""
        self._undo.append((owner, name, owner.__dict__.get(name)))
        setattr(owner, name, value)

    def wrap(self, owner: Any, name: str, key: str, *, only_collecting: bool = False) -> None:
        """Replace ``owner.name`` by a timed wrapper."""
        self.replace(owner, name, self.timed(getattr(owner, name), key, only_collecting=only_collecting))

    def restore(self) -> None:
        for owner, name, previous in reversed(self._undo):
            if previous is None:
                delattr(owner, name)
            else:
                setattr(owner, name, previous)
        self._undo.clear()


class _TimedRunner:
    """Stands in for the environment's ``mujoco.rollout.Rollout``: times its ``rollout`` calls as physics."""

    def __init__(self, runner: Any, timer: CallTimer) -> None:
        self._runner = runner
        self.rollout = timer.timed(runner.rollout, "physics")

    def __getattr__(self, name: str) -> Any:
        return getattr(self._runner, name)


def _instrument(trainer: MAPPOTrainer, env: TransportEnv, timer: CallTimer) -> None:
    collect = trainer.collect_rollout

    def collect_rollout() -> dict[str, float]:
        timer.collecting = True
        try:
            return collect()
        finally:
            timer.collecting = False

    timer.replace(trainer, "collect_rollout", timer.timed(collect_rollout, "rollout"))
    timer.wrap(trainer, "update", "update")
    timer.wrap(trainer, "_actor_step", "actor_steps")
    timer.wrap(trainer, "_critic_step", "critic_steps")
    timer.wrap(trainer.actor, "forward", "policy_inference", only_collecting=True)
    timer.wrap(trainer.critic, "forward", "policy_inference", only_collecting=True)
    timer.wrap(env, "step", "env_step")
    timer.wrap(env.safety, "filter_batch", "safety_filter")
    timer.replace(env, "_rollout", _TimedRunner(env._rollout, timer))


def _split(seconds: dict[str, float], iterations: int) -> dict[str, float]:
    """The module doc's split in seconds per iteration."""
    parts = {
        "physics": seconds["physics"],
        "safety_filter": seconds["safety_filter"],
        "env_bookkeeping": seconds["env_step"] - seconds["physics"] - seconds["safety_filter"],
        "policy_inference": seconds["policy_inference"],
        "buffer": seconds["rollout"] - seconds["env_step"] - seconds["policy_inference"],
        "update": seconds["update"],
    }
    return {name: parts[name] / iterations for name in SPLIT}


def _timed_training(env: TransportEnv, experiment: Experiment, method: str, config: MAPPOConfig, iterations: int,
                    normalize_inputs: bool, actor_state: dict[str, Any] | None) -> dict[str, Any]:
    torch.manual_seed(0)
    actor, critic, _ = build_networks(get_method(method), env, init_log_std=experiment.model.init_log_std,
                                      normalize_inputs=normalize_inputs)
    if actor_state is not None:
        actor.load_state_dict(actor_state)
    trainer = MAPPOTrainer(env, actor, critic, config)
    trainer.train_iteration()  # warm-up: first reset, allocator, lazy initialization
    timer = CallTimer()
    _instrument(trainer, env, timer)
    try:
        begin = time.perf_counter()
        for _ in range(iterations):
            trainer.train_iteration()
        elapsed = time.perf_counter() - begin
    finally:
        timer.restore()
    seconds = timer.seconds
    split = _split(seconds, iterations)
    iteration_s = sum(split.values())
    steps = iterations * env.num_envs * config.rollout_length
    return {
        "env_steps_per_s": steps / elapsed,
        "rollout_env_steps_per_s": steps / seconds["rollout"],
        "update_share": split["update"] / iteration_s,
        "update_s_per_iteration": split["update"],
        "iteration_s": iteration_s,
        "split_s_per_iteration": split,
        "split_shares": {name: value / iteration_s for name, value in split.items()},
        "update_actor_steps_s": seconds["actor_steps"] / iterations,
        "update_critic_steps_s": seconds["critic_steps"] / iterations,
    }


def _env_only_steps_per_s(env: TransportEnv, steps: int) -> float:
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    action = np.zeros((env.num_envs, env.num_agents, env.act_dim))
    begin = time.perf_counter()
    for _ in range(steps):
        action = 0.9 * action + 0.1 * rng.uniform(-1.0, 1.0, action.shape)
        env.step(action)
    return env.num_envs * steps / (time.perf_counter() - begin)


def _install_expert_starts(env: TransportEnv, experiment: Experiment, episodes: int) -> dict[str, float]:
    """Record ``episodes`` oracle episodes and make ``expert_starts.fraction`` of ``env``'s episodes start along
    them, as a training run does (:func:`learning.dereco.stages.use_expert_starts`); what was installed."""
    fraction = experiment.expert_starts.fraction
    if episodes == 0 or fraction == 0.0:
        return {"fraction": 0.0, "episodes": 0, "snapshots": 0, "record_s": 0.0}
    from controllers.oracle import OracleController
    from learning.dereco.expert_starts import record_expert_starts
    from learning.dereco.stages import expert_start_seed_range

    begin = time.perf_counter()
    snapshots, stats = record_expert_starts(env.scenario, OracleController(env.scenario.sim.control_period),
                                            episodes, expert_start_seed_range(0)[0], num_envs=env.num_envs)
    env.set_start_states(snapshots, fraction)
    return {"fraction": fraction, "episodes": episodes, "snapshots": len(snapshots), "oracle_success": stats["success"],
            "record_s": time.perf_counter() - begin}


def run(args: argparse.Namespace) -> dict:
    torch.set_num_threads(TRAIN_TORCH_THREADS)
    actor_state, actor_path = trained_actor_state(args.actor_from, args.method)
    experiment = load_experiment(args.experiment)
    scenario = experiment.load_scenario()
    num_envs = args.num_envs or experiment.budget.num_envs or scenario.sim.num_envs
    env = TransportEnv(scenario, num_envs=num_envs, domain_randomization=experiment.domain_randomization)
    try:
        expert_starts = _install_expert_starts(env, experiment, args.expert_start_episodes)
        config = MAPPOConfig.from_settings(experiment.mappo, seed=0)
        ours = _timed_training(env, experiment, args.method, config, args.iterations,
                               normalize_inputs=experiment.model.normalize_inputs, actor_state=actor_state)
        raw_rate = raw_rollout_steps_per_s(env, config.rollout_length)
        result: dict = {
            "benchmark": NAME,
            "experiment": experiment.name,
            "scenario": scenario.name,
            "method": args.method,
            "batch": env.num_envs,
            "torch_threads": TRAIN_TORCH_THREADS,
            "settings": {name: getattr(config, name) for name in COST_SETTINGS},
            "expert_starts": expert_starts,
            "actor_from": actor_path,
            **ours,
            "calibration": {"raw_rollout_steps_per_s": raw_rate, "reference_qp_solve_us": reference_qp_solve_us()},
            "fraction_of_physics_ceiling": ours["env_steps_per_s"] / raw_rate,
        }
        if not args.no_reference:
            defaults = MAPPOConfig()
            # a loaded actor keeps the experiment's input normalization (its weights include the running statistics)
            reference = _timed_training(env, experiment, args.method, defaults, args.iterations,
                                        normalize_inputs=actor_state is not None and experiment.model.normalize_inputs,
                                        actor_state=actor_state)
            result["reference_settings"] = {name: getattr(defaults, name) for name in COST_SETTINGS}
            result.update({f"reference_{key}": value for key, value in reference.items()})
            result["speedup_over_reference"] = ours["env_steps_per_s"] / reference["env_steps_per_s"]
        result["reference_env_only_steps_per_s"] = _env_only_steps_per_s(env, 2 * config.rollout_length)
        result["fraction_of_env_only"] = ours["env_steps_per_s"] / result["reference_env_only_steps_per_s"]
    finally:
        env.close()
    return result
