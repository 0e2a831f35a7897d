"""One MAPPO training stage, resumable: iterations, step-size schedule, held-out evaluation, best checkpoint.

:func:`run_mappo_stage` trains until the stage's environment-step budget, top to bottom:

1. Resume from ``latest.pt`` when it holds this stage (else ``initialize`` prepares the new trainer).
2. Each iteration: set the learning-rate factors (:class:`StepSchedule`), call ``before_iteration`` (stage 3's
   blend weight), run :meth:`MAPPOTrainer.train_iteration`, log the statistics to ``<stage>_log.csv`` and to
   TensorBoard. Every ``evaluation.every`` iterations and after the last one, the deployable policy is evaluated
   deterministically on the run's selection seeds (:mod:`learning.runs.held_out`); an iterate that beats the best so
   far (higher success, ties broken by the lower final error) is written to ``<stage>_best.pt``. ``latest.pt``
   is written every ``checkpoint_every`` iterations, at every evaluation and after the last iteration, and after
   the iteration a Ctrl-C arrived in, before the run stops (:mod:`learning.runs.interrupts`).
3. After the last iteration, the best and the last iterate are evaluated again on other held-out seeds (the
   final seeds, ``evaluation.final_trials`` episodes per object: selecting and judging on the same episodes
   would favour the best by luck); the better one is returned and ``<stage>_selection.json`` says which, with
   both figures. Without evaluation (``evaluation.every = 0``) the last iterate is returned.

The schedule factors multiply the trainer's learning rates (:meth:`MAPPOTrainer.set_lr_factors`); for
iteration k of K (k = 0, 1, ...)::

    schedule   s_k = 1 - (1 - final_lr_fraction) k / K   with lr_schedule "linear", else 1
    warm-up    w_k = min(1, (k + 1) / (W + 1))            W = warmup_iterations (stage 3), 1 when W = 0
    actor factor s_k w_k, critic factor s_k.

During the warm-up (k < W) the KL-adaptive rule leaves the rate alone: the reduced steps make a small KL that
would otherwise raise the base rate for when the warm-up ends.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from tqdm import tqdm

from hybrid_transport.benchmarks.calibration import raw_rollout_steps_per_s
from hybrid_transport.task.env import TransportEnv
from learning.ppo.mappo import MAPPOConfig, MAPPOTrainer
from learning.ppo.networks import Actor, Critic
from learning.runs.checkpoints import (
    LATEST,
    best_name,
    load_checkpoint,
    policy_state,
    save_checkpoint,
    selection_name,
    without_trainer,
    write_json,
)
from learning.runs.held_out import better, evaluate_held_out
from learning.runs.interrupts import deferred_interrupt
from learning.runs.run_context import RunContext
from learning.runs.seeds import FINAL_EVAL_SEED_OFFSET, SELECTION_SEED_OFFSET, held_out_seed, stage_seed_budget
from learning.runs.tensorboard_log import ScalarLog
from learning.runs.training_log import LOG_COLUMNS, TrainingLog

#: control periods of the calibration rollout logged at every held-out evaluation (learning.runs.training_log)
CALIBRATION_STEPS = 20


@dataclass(frozen=True)
class StepSchedule:
    """Learning-rate factors per iteration (module doc)."""

    lr_schedule: str
    final_lr_fraction: float
    warmup_iterations: int = 0

    def factors(self, k: int, iterations: int) -> tuple[float, float]:
        s = 1.0 - (1.0 - self.final_lr_fraction) * k / iterations if self.lr_schedule == "linear" else 1.0
        w = min(1.0, (k + 1) / (self.warmup_iterations + 1))
        return s * w, s

    def adapts(self, k: int) -> bool:
        """Whether the KL rule may change the rate after iteration k (not during the warm-up)."""
        return k >= self.warmup_iterations


def _transport_env(env: Any) -> TransportEnv:
    """The transport environment inside the stage's wrappers (the monitor, stage 1's delayed privilege)."""
    while not isinstance(env, TransportEnv):
        env = env.env
    return env


def run_mappo_stage(
    context: RunContext,
    *,
    stage: str,
    actor: Actor,
    critic: Critic,
    spec: dict[str, Any],
    config: MAPPOConfig,
    target_steps: int,
    seed_offset: int,
    warmup_iterations: int = 0,
    initialize: Callable[[MAPPOTrainer], None] | None = None,
    before_iteration: Callable[[MAPPOTrainer, int], dict[str, float]] | None = None,
    deployable: Callable[[Actor], Actor] = lambda actor: actor,
    held_out_prior: np.ndarray | None = None,
) -> dict[str, Any]:
    """Train (or resume) the stage (module doc); return the kept iterate's policy checkpoint with trainer state.

    The returned state's ``env_steps`` are the kept iterate's; ``stage_env_steps`` those the whole stage spent.

    ``seed_offset`` is the stage's first episode seed within the run (:mod:`learning.runs.seeds`);
    ``deployable`` maps the trained actor to the one that is shipped and evaluated (stage 3 with a blend: the
    actor with the encoder alone); ``before_iteration(trainer, iterations)`` may set per-iteration state and
    returns statistics for the log. With ``held_out_prior`` (A, P), every held-out evaluation (the selection's and
    the final one) gives the actor that p until a hand of its episode probes the object, the true p after
    (:class:`~learning.runs.held_out.ContactRevealController`).
    """
    experiment, env = context.experiment, context.env
    evaluation = experiment.evaluation
    trainer = MAPPOTrainer(env, actor, critic, config)
    latest = context.run_dir / LATEST
    wall_time = 0.0
    if latest.is_file() and (state := load_checkpoint(latest))["stage"] == stage:
        trainer.load_state_dict(state["trainer"])
        wall_time = float(state["wall_time_s"])
    elif initialize is not None:
        initialize(trainer)
    log = TrainingLog(context.run_dir / f"{stage}_log.csv", LOG_COLUMNS, key="iteration")
    log.open(resume_after=trainer.iteration)
    scalars = ScalarLog(context.run_dir, stage, purge_after=trainer.env_steps)

    steps_per_iteration = env.num_envs * config.rollout_length
    iterations = max(1, math.ceil(target_steps / steps_per_iteration))
    if iterations > stage_seed_budget(seed_offset):
        raise ValueError(f"{stage} needs {iterations} iterations, more than its {stage_seed_budget(seed_offset)} "
                         "training seeds: lower budget.steps or raise budget.num_envs / mappo.rollout_length")
    seed_ranges = [*context.seed_ranges_before, (config.seed, config.seed + iterations)]
    schedule = StepSchedule(config.lr_schedule, config.final_lr_fraction, warmup_iterations)
    best_path = context.run_dir / best_name(stage)
    best = load_checkpoint(best_path)["held_out"] if best_path.is_file() else None

    def snapshot(**extra: Any) -> dict[str, Any]:
        return policy_state(method=context.method, stage=stage, actor=deployable(actor), spec=spec,
                            one_hot_shapes=context.scenario.objects.one_hot_shapes,
                            privileged=context.scenario.objects.privileged,
                            scenario_name=context.scenario.name, seed=context.seed, env_steps=trainer.env_steps,
                            total_env_steps=context.steps_before + trainer.env_steps, seed_ranges=seed_ranges,
                            wall_time_s=wall_time, trainer=trainer, iteration=trainer.iteration,
                            target_iterations=iterations, provenance=context.provenance, **extra)

    def held_out(state: dict[str, Any], offset: int, trials: int, label: str) -> dict[str, Any]:
        summary = evaluate_held_out(context.scenario, without_trainer(state), trials=trials, label=label,
                                    seed=held_out_seed(context.seed, offset), fixed_priv=held_out_prior,
                                    reveal_on_contact=held_out_prior is not None)
        summary.pop("result")
        return summary

    env.pop()  # start the statistics afresh (stage 2's collection also ran through the monitor)
    description = f"{context.method} {stage}"
    try:
        with tqdm(total=iterations * steps_per_iteration, initial=trainer.env_steps, desc=description, unit="step",
                  unit_scale=True, dynamic_ncols=True, disable=not context.progress) as bar, \
                deferred_interrupt() as interrupt:
            while trainer.iteration < iterations:
                trainer.set_lr_factors(*schedule.factors(trainer.iteration, iterations),
                                       adapt=schedule.adapts(trainer.iteration))
                extra_stats = before_iteration(trainer, iterations) if before_iteration is not None else {}
                start = time.perf_counter()
                stats = trainer.train_iteration()
                stats.update(env.pop())
                wall_time += time.perf_counter() - start
                stats.update(extra_stats, total_env_steps=context.steps_before + trainer.env_steps,
                             wall_time_s=wall_time)
                evaluate_now = evaluation.every > 0 and (trainer.iteration % evaluation.every == 0
                                                         or trainer.iteration == iterations)
                if evaluate_now:
                    begin = time.perf_counter()
                    summary = held_out(snapshot(), SELECTION_SEED_OFFSET, evaluation.trials,
                                       f"{stage} held-out")
                    stats.update(held_out_success=summary["success"], held_out_final_error_m=summary["final_error_m"],
                                 held_out_time_s=time.perf_counter() - begin,
                                 calibration_raw_rollout_steps_per_s=raw_rollout_steps_per_s(
                                     _transport_env(env), CALIBRATION_STEPS))
                    per_object = summary["per_object"]
                    stats.update({f"held_out_success_{name}": rate for name, rate in per_object.items()})
                    context.log(f"{stage} iteration {trainer.iteration}: held-out success {summary['success']:.3f} ("
                                + ", ".join(f"{name} {rate:.2f}" for name, rate in per_object.items()) + ")")
                    if better(summary, best):
                        best = summary
                        save_checkpoint(best_path, snapshot(held_out=summary))
                log.append(stats)
                scalars.write(stats, step=trainer.env_steps)
                bar.update(steps_per_iteration)
                bar.set_postfix({"env-steps/s": f"{stats['env_steps_per_s']:.0f}",
                                 "reward": f"{stats['mean_reward']:.2f}", "success": f"{stats['success']:.2f}"})
                if (evaluate_now or trainer.iteration % experiment.budget.checkpoint_every == 0
                        or trainer.iteration == iterations or interrupt.requested):
                    save_checkpoint(latest, snapshot())
                if interrupt.requested:  # Ctrl-C during the iteration: stop here, latest.pt written
                    raise KeyboardInterrupt
    finally:
        scalars.close()
    last = snapshot(stage_env_steps=trainer.env_steps)
    if evaluation.every == 0 or best is None:
        return last
    return _select(context, stage, last, load_checkpoint(best_path),
                   lambda state, label: held_out(state, FINAL_EVAL_SEED_OFFSET, evaluation.final_trials, label))


def _select(context: RunContext, stage: str, last: dict[str, Any], best: dict[str, Any],
            judge: Callable[[dict[str, Any], str], dict[str, Any]]) -> dict[str, Any]:
    """Best against last on the final held-out seeds; write the selection file; return the kept one."""
    last_final = judge(last, f"{stage} last")
    best_final = last_final if best["iteration"] == last["iteration"] else judge(best, f"{stage} best")
    kept, state = ("best", best) if better(best_final, last_final) else ("last", last)
    record = {
        "stage": stage,
        "kept": kept,
        "kept_iteration": int(state["iteration"]),
        "rule": "higher held-out success on the final seeds, then lower final error; ties keep the last iterate",
        "last": {"iteration": int(last["iteration"]), "final": last_final},
        "best": {"iteration": int(best["iteration"]), "selection": best["held_out"], "final": best_final},
    }
    write_json(context.run_dir / selection_name(stage), record)
    state = {**state, "stage_env_steps": last["stage_env_steps"]}
    context.log(f"{context.method} {stage}: kept the {kept} iterate (iteration {state['iteration']}): held-out "
                f"success {best_final['success']:.3f} (best, iteration {best['iteration']}) against "
                f"{last_final['success']:.3f} (last, iteration {last['iteration']}) over "
                f"{last_final['episodes']} episodes")
    return {**state, "selection": record}
