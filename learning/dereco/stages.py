"""Training runs: the three DeReCo stages and the end-to-end MAPPO baselines (paper, Method section).

A run is (experiment, method, seed) in a run folder (layout: :mod:`learning.runs.checkpoints`). A sweep calls
:func:`run_experiment` for every (method, seed) of an experiment: it trains a run, continues it from its last
checkpoint after a kill, and skips it once its ``policy.pt`` exists.

DeReCo, one call of :func:`train` with ``method = "dereco"``:

1. **Stage 1, teacher with privileged information.** MAPPO trains the actor pi(a | o_i, p_i) and the critic
   V(o_i, o_j, p_i) (the networks of MAPPO w PI) for ``(1 - budget.stage3_fraction) * budget.steps`` environment
   steps (:mod:`learning.runs.mappo_stage`: held-out evaluation, best iterate kept); ``expert_starts.fraction`` of its
   episodes start from expert states (:mod:`learning.dereco.expert_starts`); ``stage1.delayed_priv_fraction`` of them
   hide p from the actor at first (:mod:`learning.dereco.delayed_privilege`); ``stage1.init_from`` continues another
   stage-1 checkpoint instead of a fresh initialization; ``stage1.select = "contact_reveal"`` keeps the iterate
   that succeeds best when given the prior until a hand probes the object (the student's information regime)
   instead of the one that does with the true p from the first step.
2. **Stage 2, adaptive encoder** (:mod:`learning.dereco.stage2`): data from the kept stage-1 policy, the encoder fitted
   to its representations (``stage2.dagger_rounds`` rounds of relabelled student rollouts added; with
   ``stage2.targets = "shown"`` every episode is collected under contact reveal, so each target embeds the p the
   teacher was shown at that step, the prior before contact) and judged
   against the trivial predictor, on the fitted data and on fresh rollouts of its student. With evaluation on,
   the pipeline's report follows on the final held-out seeds: the teacher with the true, the data's mean and the
   prior privileged information, and the stage-1 actor with the new encoder before any fine-tuning
   (``stage2_report.json``).
3. **Stage 3, fine-tuning** (:mod:`learning.dereco.stage3`): the stage-1 actor with its encoder replaced by the frozen
   stage-2 encoder (or blended into it), the critic and its value normalizer from stage 1; MAPPO with the
   ``stage3`` learning rates and warm-up for ``budget.stage3_fraction * budget.steps`` steps; optimizers start
   afresh; ``stage3.init_log_std``, ``min_log_std`` and ``lr_schedule`` give it exploration and a step size of
   its own.

Each stage writes its result atomically when it finishes (``stage1.pt``, ``stage2.pt``, ``policy.pt``), and
the MAPPO stages write ``latest.pt`` while they run. Rerunning skips the finished stages and continues the
unfinished one from ``latest.pt`` (stage 2 is redone from its start). The five baselines
(:mod:`learning.dereco.methods`) are one MAPPO stage each.

Expert starts apply to every MAPPO stage trained from scratch: the five baselines, recurrent ones included, and
DeReCo's stage 1; stages 2 and 3 always start at home. A recurrent actor begins an episode restored from an
expert state with a zero hidden state, as it begins one at home: it has seen nothing of that episode, which is
what a zero state says. Table I's budget needs them: MAPPO w/o PI + LSTM seed 0 trained with every episode at home
(``checkpoints/ablations/mappo_wo_pi_lstm_seed0_home_starts``) never succeeded on a held-out check in 3.1 M steps,
its tracking reward flat at 0.06, where MAPPO w/o PI, with them, first succeeded at 1.8 M.

Domain randomization (the experiment's ``[domain_randomization]``, :mod:`hybrid_transport.deploy.domain_randomization`):
the training environment, and so every stage's rollouts (stage 2's collection included), draws its link, low-pass and
sensor parameters per episode and environment and uses the section's servo ranges; the held-out evaluations build
their environments from the scenario as given, without it. The ranges are in run.json (``domain_randomization.*``)
and run.log, the deployment scenario's file and hash in the provenance.

Seeds: :mod:`learning.runs.seeds`. Network initialization uses ``torch.manual_seed(seed)``.
"""

from __future__ import annotations

import dataclasses
import shutil
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import torch

from hybrid_transport.config.scenario import DEPLOYMENT_SECTIONS, Scenario, load_scenario
from hybrid_transport.provenance import provenance, repo_relative
from hybrid_transport.results_writing import results_lock
from hybrid_transport.task.env import TransportEnv
from learning.dereco.delayed_privilege import DelayedPrivilege, prior_privileged_information
from learning.dereco.methods import MethodSpec, actor_from_spec, actor_spec, build_networks, get_method
from learning.dereco.stage2 import (
    STAGE2_LOG_COLUMNS,
    collect_encoder_dataset,
    mean_raw_priv,
    student_rollout_losses,
    train_adaptive_encoder,
)
from learning.dereco.stage3 import blended_actor, deployable, set_blend, stage3_actor
from learning.ppo.mappo import MAPPOConfig, MAPPOTrainer
from learning.ppo.networks import Actor, Encoder, build_critic
from learning.runs.checkpoints import (
    EXPERIMENT_COPY,
    POLICY,
    STAGE1,
    STAGE2,
    check_run_settings,
    load_checkpoint,
    policy_state,
    save_checkpoint,
    without_trainer,
    write_json,
)
from learning.runs.experiment import Experiment, default_settings
from learning.runs.held_out import evaluate_held_out
from learning.runs.mappo_stage import run_mappo_stage
from learning.runs.run_context import RunContext
from learning.runs.seeds import (
    EXPERT_START_SEED_OFFSET,
    FINAL_EVAL_SEED_OFFSET,
    STAGE1_SEED_OFFSET,
    STAGE2_SEED_OFFSET,
    STAGE3_SEED_OFFSET,
    held_out_seed,
)
from learning.runs.tensorboard_log import ScalarLog
from learning.runs.training_log import RolloutMonitor, TrainingLog
from learning.runs.validation import ExperimentError

STAGE1_NAME, STAGE3_NAME, END_TO_END_NAME = "stage1", "stage3", "mappo"
STAGE2_REPORT = "stage2_report.json"

#: run.json keys a resumed run may change: budgets, how often to checkpoint, names and where the files are
FREE_SETTINGS = ("budget.steps", "budget.stage3_fraction", "budget.checkpoint_every", "scenario_file",
                 "experiment_file", "experiment.name", "experiment.description", "experiment.methods",
                 "experiment.seeds", "experiment.scenario")
#: the sections only DeReCo's stages read: a resumed end-to-end MAPPO run may change them
STAGED_SECTIONS = ("stage1", "stage2", "stage3")


def free_settings(spec: MethodSpec, record: dict[str, Any]) -> tuple[str, ...]:
    """The run.json keys of ``record`` a resumed run of ``spec`` may change: :data:`FREE_SETTINGS`, and for an
    end-to-end method the settings of the stages it never runs (:data:`STAGED_SECTIONS`)."""
    if spec.staged:
        return FREE_SETTINGS
    unread = {key for key in record if key.split(".", 1)[0] in STAGED_SECTIONS}
    unread |= {key for key in default_settings() if key.split(".", 1)[0] in STAGED_SECTIONS}
    return (*FREE_SETTINGS, *sorted(unread))


def run_record(experiment: Experiment, scenario: Scenario, method: str, seed: int, num_envs: int) -> dict[str, Any]:
    """The settings stored in run.json, one key per setting (``mappo.actor_lr``); see :data:`FREE_SETTINGS`."""
    record: dict[str, Any] = {"method": method, "seed": seed, "num_envs": num_envs, "scenario": scenario.name,
                              "scenario_file": repo_relative(scenario.source) if scenario.source else "",
                              "experiment_file": repo_relative(experiment.source) if experiment.source else ""}
    for name, value in experiment.content().items():
        if isinstance(value, dict):
            record.update({f"{name}.{key}": item for key, item in value.items()})
        else:
            record[f"experiment.{name}"] = value
    return record


@dataclass(frozen=True)
class RunOutcome:
    """What :func:`run_experiment` did: ``status`` "trained" (finished now) or "skipped" (finished before)."""

    run_dir: Path
    policy: Path
    status: str


def run_dir_of(out_dir: str | Path, method: str, seed: int) -> Path:
    """The folder of run (method, seed) under a sweep's output folder."""
    return Path(out_dir) / f"{method}_seed{seed}"


def run_experiment(experiment: Experiment, method: str, seed: int, out_dir: str | Path, *,
                   progress: bool = False) -> RunOutcome:
    """Train run (method, seed) of ``experiment`` in ``out_dir/<method>_seed<seed>``: skip it when finished,
    continue it from its checkpoints when started. The sweep's unit of work."""
    run_dir = run_dir_of(out_dir, method, seed)
    if (run_dir / POLICY).is_file():
        return RunOutcome(run_dir, run_dir / POLICY, "skipped")
    policy = train(experiment.load_scenario(), experiment, run_dir, method=method, seed=seed, progress=progress)
    return RunOutcome(run_dir, policy, "trained")


def train(scenario: Scenario, experiment: Experiment, run_dir: str | Path, *, method: str, seed: int,
          progress: bool = True) -> Path:
    """Run (or resume) the training of ``method`` with run seed ``seed``; return the finished policy's path.

    Every input is checked before the run folder is touched; then the run holds its folder until it returns
    (:func:`~hybrid_transport.results_writing.results_lock`), so that a second ``train`` or a sweep's run into
    the same folder is refused in one line instead of both writing its checkpoints."""
    run_dir = Path(run_dir)
    spec = get_method(method)
    _check_deployment(scenario, experiment)
    num_envs = experiment.budget.num_envs or scenario.sim.num_envs
    record = run_record(experiment, scenario, method, seed, num_envs)
    if spec.staged and not (run_dir / STAGE1).is_file():
        initial_teacher(experiment)  # a bad stage1.init_from is refused before the run folder is touched
    run_dir.mkdir(parents=True, exist_ok=True)
    with results_lock(run_dir):
        return _train_held(scenario, experiment, run_dir, spec, record, method, seed, num_envs, progress)


def _train_held(scenario: Scenario, experiment: Experiment, run_dir: Path, spec: MethodSpec, record: dict[str, Any],
                method: str, seed: int, num_envs: int, progress: bool) -> Path:
    """:func:`train` once its inputs are checked and it holds the run folder."""
    check_run_settings(run_dir, record, free_settings(spec, record), defaults=default_settings())
    if experiment.source and Path(experiment.source).is_file():
        shutil.copyfile(experiment.source, run_dir / EXPERIMENT_COPY)
    policy_path = run_dir / POLICY
    if policy_path.is_file():
        return policy_path
    origin = provenance(scenario_file=scenario.source or None, experiment_file=experiment.source or None,
                        experiment_digest=experiment.digest(), deployment_file=experiment.deployment_path)
    randomization = experiment.domain_randomization
    env = RolloutMonitor(TransportEnv(scenario, num_envs=num_envs, domain_randomization=randomization))
    try:
        context = RunContext(run_dir, scenario, experiment, method, seed, env, progress, origin)
        if randomization is not None:
            context.log(f"domain randomization of the training environment: {randomization.describe()}")
        final = _train_dereco(context) if spec.staged else _train_end_to_end(context, spec)
    finally:
        env.close()
    save_checkpoint(policy_path, without_trainer(final))
    return policy_path


def _check_deployment(scenario: Scenario, experiment: Experiment) -> None:
    """A run whose experiment names a deployment trains on a scenario carrying that deployment's chain and sensors
    (as :meth:`Experiment.load_scenario` builds it): refuse one that does not, rather than train without them."""
    deployment = experiment.deployment_path
    if deployment is None:
        return
    lent = load_scenario(deployment)
    differing = [name for name in DEPLOYMENT_SECTIONS if getattr(scenario, name) != getattr(lent, name)]
    if differing:
        raise ValueError(f"experiment key 'domain_randomization.deployment' = "
                         f"{experiment.domain_randomization.deployment!r}: the training scenario '{scenario.name}' "
                         f"has other [{differing[0]}]; build it with Experiment.load_scenario() (or "
                         "hybrid_transport.config.scenario.with_deployment)")


# ------------------------------------------------------------------------------------------- expert starts


def expert_start_seed_range(run_seed_base: int) -> tuple[int, int]:
    """Episode seeds of the expert runs that give the start states (one batch, seeded once)."""
    seed = run_seed_base + EXPERT_START_SEED_OFFSET
    return seed, seed + 1


def use_expert_starts(context: RunContext, enabled: bool) -> tuple[tuple[int, int], ...]:
    """Install (or remove) the expert start states of :mod:`learning.dereco.expert_starts` in the training environment.

    Returns the seed ranges used (empty when disabled). The snapshots are not stored in checkpoints: they are
    recorded again, identically, from their fixed seed when a run resumes.
    """
    settings = context.experiment.expert_starts
    env = context.env.env
    if not isinstance(env, TransportEnv):
        raise TypeError("expert start states need the TransportEnv itself inside the rollout monitor")
    if not enabled or settings.fraction == 0.0:
        env.set_start_states((), 0.0)
        return ()
    from controllers.registry import controller_factory
    from learning.dereco.expert_starts import record_expert_starts

    seed_range = expert_start_seed_range(context.seed_base)
    expert = controller_factory(settings.expert, context.scenario, options={})()
    snapshots, stats = record_expert_starts(context.scenario, expert, settings.episodes, seed_range[0],
                                            after_probe_steps=settings.after_probe_steps, num_envs=env.num_envs)
    if not snapshots:
        raise RuntimeError(f"the {settings.expert} controller succeeded in none of {settings.episodes} episodes: "
                           "no expert start states to train from")
    context.log(f"expert start states: {len(snapshots)} snapshots from {stats['success']:.2f} successful "
                f"{settings.expert} episodes; {settings.fraction:.2f} of the training episodes start from one")
    env.set_start_states(snapshots, settings.fraction)
    return (seed_range,)


# ------------------------------------------------------------------------------------------------ the runs


def _build_networks(context: RunContext, method: MethodSpec):
    torch.manual_seed(context.seed)
    model = context.experiment.model
    return build_networks(method, context.env, init_log_std=model.init_log_std,
                          normalize_inputs=model.normalize_inputs)


def _train_end_to_end(context: RunContext, method: MethodSpec) -> dict[str, Any]:
    actor, critic, spec = _build_networks(context, method)
    context = dataclasses.replace(context, seed_ranges_before=use_expert_starts(context, True))
    config = MAPPOConfig.from_settings(context.experiment.mappo, seed=context.seed_base + STAGE1_SEED_OFFSET)
    return run_mappo_stage(context, stage=END_TO_END_NAME, actor=actor, critic=critic, spec=spec, config=config,
                           target_steps=context.experiment.budget.steps, seed_offset=STAGE1_SEED_OFFSET)


def initial_teacher(experiment: Experiment) -> dict[str, Any] | None:
    """The stage-1 checkpoint ``stage1.init_from`` names, loaded and checked (None if it names none); an
    ExperimentError naming the key if the file is missing, is no checkpoint or is no stage-1 one with its trainer.
    :func:`train` calls it before it writes anything, so a bad file leaves no run folder behind."""
    path = experiment.init_from_path
    if path is None:
        return None
    key = f"experiment key 'stage1.init_from' = {experiment.stage1.init_from!r}"
    if not path.is_file():
        raise ExperimentError(f"{key}: no file {path}")
    try:
        initial = load_checkpoint(path)
    except ValueError as error:
        raise ExperimentError(f"{key}: {error}") from None
    if initial.get("stage") != STAGE1_NAME or "trainer" not in initial:
        raise ExperimentError(f"{key}: {path} is a {initial.get('stage')!r} checkpoint: expected a stage-1 "
                              "checkpoint with its trainer (a run's stage1.pt)")
    return initial


def _start_from(initial: dict[str, Any], trainer: MAPPOTrainer) -> None:
    """Start a stage-1 trainer from another stage-1 checkpoint's actor, critic and value normalizer (checked by
    :func:`initial_teacher`)."""
    trainer.actor.load_state_dict(initial["actor"])
    trainer.critic.load_state_dict(initial["trainer"]["critic"])
    if trainer.value_norm is not None:
        trainer.value_norm.load_state_dict(initial["trainer"]["value_norm"])


def _train_dereco(context: RunContext) -> dict[str, Any]:
    experiment, run_dir = context.experiment, context.run_dir
    stage1_steps, stage3_steps = experiment.stage_steps()
    if not (run_dir / STAGE1).is_file():
        actor, critic, spec = _build_networks(context, get_method("dereco"))
        stage1_context = dataclasses.replace(context, seed_ranges_before=use_expert_starts(context, True))
        settings = experiment.stage1
        if settings.delayed_priv_fraction > 0.0:
            stage1_context = dataclasses.replace(stage1_context, env=DelayedPrivilege(
                context.env, context.env.env, fraction=settings.delayed_priv_fraction,
                max_steps=settings.delayed_priv_max_steps, reveal=settings.delayed_priv_reveal))
        initialize = None
        initial = initial_teacher(experiment)
        if initial is not None:
            # every step of the checkpoint's lineage: its own stage and whatever it was continued from
            lineage_steps = int(initial["stage_env_steps"]) + int(initial.get("init_env_steps", 0))
            stage1_context = dataclasses.replace(stage1_context, steps_before=lineage_steps,
                                                 seed_ranges_before=(*stage1_context.seed_ranges_before,
                                                                     *map(tuple, initial["training_seed_ranges"])))
            initialize = partial(_start_from, initial)
            context.log(f"stage 1 starts from {repo_relative(experiment.init_from_path)} "
                        f"({lineage_steps} environment steps)")
        config = MAPPOConfig.from_settings(experiment.mappo, seed=context.seed_base + STAGE1_SEED_OFFSET)
        selection_prior = (prior_privileged_information(context.env.env) if settings.select == "contact_reveal"
                           else None)
        state = run_mappo_stage(stage1_context, stage=STAGE1_NAME, actor=actor, critic=critic, spec=spec,
                                config=config, target_steps=stage1_steps, seed_offset=STAGE1_SEED_OFFSET,
                                initialize=initialize, held_out_prior=selection_prior)
        state["init_env_steps"] = stage1_context.steps_before  # steps of the checkpoint it started from
        save_checkpoint(run_dir / STAGE1, state)
    # Stages 2 and 3 start every episode from the scene's initial state: the LSTM encoder reads whole episodes
    # from their first step, as it will when the policy is deployed.
    use_expert_starts(context, False)
    stage1 = load_checkpoint(run_dir / STAGE1)
    teacher = actor_from_spec(stage1["actor_spec"])
    teacher.load_state_dict(stage1["actor"])

    if not (run_dir / STAGE2).is_file():
        save_checkpoint(run_dir / STAGE2, run_stage2(context, stage1, teacher))
    stage2 = load_checkpoint(run_dir / STAGE2)

    deployed = stage3_actor(teacher, encoder_from_state(stage2))
    stage3 = experiment.stage3
    actor = blended_actor(teacher, deployed) if stage3.blend_iterations > 0 else deployed
    normalize = bool(stage1["actor_spec"].get("normalize_inputs", False))
    critic = build_critic(context.env.obs_dim, context.env.priv_dim, uses_priv=True, normalize_inputs=normalize)

    def initialize(trainer: MAPPOTrainer) -> None:
        trainer.critic.load_state_dict(stage1["trainer"]["critic"])
        if trainer.value_norm is not None:
            trainer.value_norm.load_state_dict(stage1["trainer"]["value_norm"])
        if stage3.init_log_std is not None:
            with torch.no_grad():
                trainer.actor.log_std.fill_(stage3.init_log_std)

    stage3_context = dataclasses.replace(
        context,
        steps_before=int(stage1.get("init_env_steps", 0)) + int(stage1.get("stage_env_steps", stage1["env_steps"]))
        + int(stage2["env_steps"]),
        seed_ranges_before=(*map(tuple, stage1["training_seed_ranges"]), tuple(stage2["seed_range"])),
    )
    settings = dataclasses.replace(
        experiment.mappo, actor_lr=stage3.actor_lr, critic_lr=stage3.critic_lr,
        min_log_std=experiment.mappo.min_log_std if stage3.min_log_std is None else stage3.min_log_std,
        lr_schedule=stage3.lr_schedule or experiment.mappo.lr_schedule)
    config = MAPPOConfig.from_settings(settings, seed=context.seed_base + STAGE3_SEED_OFFSET,
                                       freeze_actor_encoder=True)
    return run_mappo_stage(
        stage3_context, stage=STAGE3_NAME, actor=actor, critic=critic, spec=stage3_spec(context, stage1, stage2),
        config=config, target_steps=stage3_steps, seed_offset=STAGE3_SEED_OFFSET,
        warmup_iterations=stage3.warmup_iterations, initialize=initialize, deployable=deployable,
        before_iteration=lambda trainer, _: set_blend(actor, trainer.iteration, stage3.blend_iterations))


# ------------------------------------------------------------------------------------------------- stage 2


def stage3_spec(context: RunContext, stage1: dict[str, Any], stage2: dict[str, Any]) -> dict[str, Any]:
    """The actor spec of the stage-3 (deployed) actor."""
    return actor_spec(context.env, uses_priv=False, recurrent=True,
                      normalize_inputs=bool(stage1["actor_spec"].get("normalize_inputs", False)),
                      privileged_readout=stage2["encoder_spec"].get("readout", "embedding") == "privileged")


def encoder_from_state(stage2: dict[str, Any]) -> Encoder:
    """The stage-2 encoder of a ``stage2.pt`` dict (an "embedding" read-out in checkpoints that do not say)."""
    from learning.ppo.networks import LSTMEncoder, PrivilegedLSTMEncoder

    spec = stage2["encoder_spec"]
    encoder: Encoder
    if spec.get("readout", "embedding") == "privileged":
        encoder = PrivilegedLSTMEncoder(int(spec["obs_dim"]), int(spec["priv_dim"]), int(spec["hidden_size"]),
                                        int(spec["out_dim"]))
    else:
        encoder = LSTMEncoder(int(spec["obs_dim"]), int(spec["hidden_size"]), int(spec["out_dim"]))
    encoder.load_state_dict(stage2["encoder"])
    return encoder


def run_stage2(context: RunContext, stage1: dict[str, Any], teacher: Actor) -> dict[str, Any]:
    """Collect the stage-2 data with the stage-1 policy, fit the adaptive encoder and report (module doc)."""
    settings = context.experiment.stage2
    start = time.perf_counter()
    seed = context.seed_base + STAGE2_SEED_OFFSET
    # targets "shown": every collected episode shows the actor the prior until a hand probes the object
    env = (DelayedPrivilege(context.env, context.env.env, fraction=1.0, max_steps=1, reveal="contact")
           if settings.targets == "shown" else context.env)
    dataset = collect_encoder_dataset(env, teacher, settings.episodes, seed)
    log = TrainingLog(context.run_dir / "stage2_log.csv", STAGE2_LOG_COLUMNS, key="epoch")
    log.open(resume_after=0)
    scalars = ScalarLog(context.run_dir, "stage2")
    def fit(round_: int) -> tuple[Encoder, dict[str, float]]:
        offset = round_ * settings.epochs
        encoder, losses = train_adaptive_encoder(
            dataset, teacher.encoder, settings, seed=context.seed, progress=context.progress,
            on_epoch=lambda row: _log_epoch(log, scalars, {**row, "epoch": row["epoch"] + offset}))
        scalars.write({f"held_out_{key}": value for key, value in losses.items()}, step=offset + settings.epochs)
        if settings.dagger_rounds > 0:
            context.log(f"stage 2 round {round_}: {dataset.num_sequences // 2} episodes, validation MSE "
                        f"{losses['validation_loss']:.5f} against the trivial predictor's {losses['trivial_loss']:.5f}")
        return encoder, losses

    try:
        encoder, losses = fit(0)
        for round_ in range(1, settings.dagger_rounds + 1):  # relabelled rollouts of the student (stage2.py)
            student = stage3_actor(teacher, encoder)
            dataset = dataset.concatenate(collect_encoder_dataset(env, teacher, settings.episodes,
                                                                  seed + round_, behaviour=student))
            encoder, losses = fit(round_)
    finally:
        scalars.close()
    context.log(
        f"stage 2 ({settings.readout} read-out): validation MSE {losses['validation_loss']:.5f}, trivial predictor "
        f"g(o, mean p) {losses['trivial_loss']:.5f} (ratio {losses['loss_ratio_to_trivial']:.2f}); first "
        f"{settings.early_steps} steps {losses['early_validation_loss']:.5f} against "
        f"{losses['early_trivial_loss']:.5f} (ratio {losses['early_loss_ratio_to_trivial']:.2f}); predicting the "
        f"mean embedding {losses['mean_target_loss']:.5f}")
    probe_seed = seed + 1 + settings.dagger_rounds
    probe = student_rollout_losses(env, teacher, stage3_actor(teacher, encoder), encoder,
                                   dataset.priv[dataset.mask].mean(dim=0), episodes=settings.episodes,
                                   seed=probe_seed, early_steps=settings.early_steps)
    context.log(
        f"stage 2 encoder on the student's own rollouts ({settings.episodes} episodes): MSE {probe['loss']:.5f} "
        f"against the trivial predictor's {probe['trivial_loss']:.5f} (ratio {probe['loss_ratio_to_trivial']:.2f}); "
        f"first {settings.early_steps} steps {probe['early_loss']:.5f} against {probe['early_trivial_loss']:.5f} "
        f"(ratio {probe['early_loss_ratio_to_trivial']:.2f})")
    collected_steps = int(dataset.mask[:, :: context.env.num_agents].sum())  # steps of the recorded episodes
    state = {
        "method": context.method,
        "stage": "stage2",
        "encoder": encoder.state_dict(),
        "encoder_spec": {"readout": settings.readout, "obs_dim": teacher.obs_dim, "priv_dim": teacher.encoder.priv_dim,
                         "hidden_size": encoder.hidden_size, "out_dim": encoder.out_dim},
        "losses": losses,
        "student_rollouts": probe,
        "episodes": settings.episodes,
        "env_steps": collected_steps,
        "seed_range": [seed, probe_seed + 1],
        "provenance": context.provenance,
    }
    state["pipeline"] = (_pipeline_report(context, stage1, teacher, encoder, state, mean_raw_priv(dataset, teacher))
                         if context.experiment.evaluation.every > 0 else {})
    state["wall_time_s"] = time.perf_counter() - start
    write_json(context.run_dir / STAGE2_REPORT, {"losses": losses, "student_rollouts": probe,
                                                 "pipeline": state["pipeline"]})
    return state


def _log_epoch(log: TrainingLog, scalars: ScalarLog, row: dict[str, float]) -> None:
    log.append(row)
    scalars.write(row, step=int(row["epoch"]))


def _pipeline_report(context: RunContext, stage1: dict[str, Any], teacher: Actor, encoder: Encoder,
                     stage2: dict[str, Any], priv_mean: Any) -> dict[str, Any]:
    """Teacher (true p), teacher (mean p of the stage-2 data, and the prior E[p] of the scenario: two constant
    guesses that differ by a few hundredths, and the teacher can act very differently on them), teacher given the
    prior until a hand probes the object and the true p after (what a student with a perfect encoder could know:
    :class:`~learning.runs.held_out.ContactRevealController`) and the actor with the new encoder before fine-tuning, on
    the final held-out seeds (the same episodes for all five)."""
    evaluation = context.experiment.evaluation
    seed = held_out_seed(context.seed, FINAL_EVAL_SEED_OFFSET)
    student = policy_state(method=context.method, stage="stage2_student", actor=stage3_actor(teacher, encoder),
                           spec=stage3_spec(context, stage1, stage2),
                           one_hot_shapes=context.scenario.objects.one_hot_shapes,
                           privileged=context.scenario.objects.privileged,
                           scenario_name=context.scenario.name, seed=context.seed, env_steps=0, total_env_steps=0,
                           seed_ranges=[], wall_time_s=0.0)
    teacher_state = without_trainer(stage1)
    prior = prior_privileged_information(context.env.env)
    runs = {"teacher": (teacher_state, None, False), "teacher_mean_priv": (teacher_state, priv_mean, False),
            "teacher_prior_priv": (teacher_state, prior, False), "teacher_contact_priv": (teacher_state, prior, True),
            "encoder_before_finetuning": (student, None, False)}
    report: dict[str, Any] = {"seed": seed, "trials_per_object": evaluation.final_trials,
                              "mean_priv": [float(v) for v in priv_mean], "prior_priv": prior.tolist()}
    for name, (state, fixed_priv, reveal_on_contact) in runs.items():
        summary = evaluate_held_out(context.scenario, state, seed=seed, trials=evaluation.final_trials,
                                    fixed_priv=fixed_priv, reveal_on_contact=reveal_on_contact, label=name)
        summary.pop("result")
        report[name] = summary
    context.log("stage 2 report, held-out success: " + ", ".join(
        f"{name} {report[name]['success']:.3f}" for name in runs) + f" ({report['teacher']['episodes']} episodes)")
    return report
