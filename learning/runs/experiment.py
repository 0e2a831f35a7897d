"""Experiment files: one TOML file describes training runs completely, validated like scenario files.

An experiment names a training scenario, the methods and run seeds it covers (a sweep is the grid
``methods x seeds``; one run is one (method, seed) pair, see :func:`learning.dereco.stages.run_experiment`), the
budget and every setting of MAPPO, the networks, the expert starts, the three DeReCo stages and the
evaluation during training. Every table is a frozen dataclass below (the update's is
:class:`learning.ppo.mappo.PPOSettings`); its fields are the allowed keys, with types, defaults and ranges.
Keys a file omits take this project's training defaults (``TRAIN_*`` below, each with its reason). Unknown
keys, wrong types and values out of range raise :class:`~learning.runs.validation.ExperimentError` naming the key
(``mappo.kl_target``) and what is allowed, before anything runs. Command-line overrides
(``--set mappo.actor_lr=3e-4``) are applied to the document before it is validated, so they are checked
the same way.

Example (``scenarios/experiments/dereco.toml`` is a complete file)::

    name = "dereco"
    scenario = "train.toml"             # in scenarios/, or an absolute path
    methods = ["dereco", "mappo_w_pi"]
    seeds = [0, 1, 2]

    [budget]
    steps = 5_600_000                   # MAPPO environment steps per run (DeReCo: stage 1 + stage 3)
    stage3_fraction = 0.15

    [mappo]
    lr_schedule = "kl_adaptive"
    kl_target = 0.01

    [stage2]
    readout = "privileged"

    [stage3]
    actor_lr = 1e-4
    warmup_iterations = 5

Domain randomization (``[domain_randomization]``, :mod:`hybrid_transport.deploy.domain_randomization`; absent: none, and
the run is exactly what it was before the section existed, its digest and run.json included)::

    [domain_randomization]
    deployment = "real_robot.toml"      # its [command_filters] and [sensors] replace the training scenario's
    latency.delay = [0.015, 0.06]       # s, drawn per episode and environment
    force.noise = [0.05, 0.2]           # N
    servo.kp = [0.7, 1.3]               # replaces the scenario's randomization.servo_kp

The ranges apply to the training environment only (:func:`learning.dereco.stages.train`); held-out evaluation during
training runs the training scenario (with the deployment's chain and sensors) at its written values. A range of a
filter or sensor the training scenario does not have, or a deployment file that does not exist, is refused by
:func:`load_experiment` naming the key.

The experiment's hash (:meth:`Experiment.digest`) is over its validated content, not its text, so comments and
key order do not change it.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hybrid_transport.config.scenario import Scenario, load_scenario, with_deployment
from hybrid_transport.config.schema import (
    MAX_NESTING,
    InputError,
    bounded,
    check_document,
    check_name,
    one_of,
    read_toml,
)
from hybrid_transport.deploy.domain_randomization import TABLES, DomainRandomizationSettings, check_applies
from hybrid_transport.paths import data_root, scenarios_dir
from learning.dereco.delayed_privilege import REVEAL_RULES
from learning.dereco.methods import METHODS, get_method
from learning.ppo.mappo import LR_SCHEDULES, PPOSettings
from learning.runs.seeds import MAX_RUN_SEED
from learning.runs.validation import ExperimentError, parse_section

# MAPPO settings for this 2-core machine, changed from the reference defaults (rollout_length 200, ppo_epochs 15,
# num_minibatches 1). Measured on the train scenario (32 environments, 1 torch thread): with the machine otherwise
# idle the reference settings spend 2.0-2.3 s updating per 1.85 s of rollout (6400 env steps), about 1650
# env-steps/s; these spend 0.3-0.4 s per 1.0-1.2 s of rollout (3200 env steps), about 2300 env-steps/s. Sharing
# the cores with a training run, `hybrid-transport bench train` (which reruns the comparison) gave 1237 against
# 2259 env-steps/s (x1.83). 100 steps is a multiple of the recurrent chunk length 10 and bootstraps GAE across
# iteration boundaries as 200 does.
#
# Entropy bonus 0 instead of the reference 0.01. Measured on the train scenario (stage 1, seed 0): with 0.01 every
# action dimension's std rose steadily, from 1.0 to 1.36-1.66 within 240 iterations (770k env steps), while no
# episode succeeded; actions are clipped to [-1, 1], so the bonus alone drives the std up towards bang-bang
# commands that cannot hold a grasp. Isaac Lab-style continuous-control PPO commonly uses none.
#
# Step size: the actor's learning rate adapts to the KL of each update (learning/ppo/mappo.py, "Step size"; target
# 0.01, as in rsl_rl) instead of the reference's constant 5e-4, and there is no target-KL stop. Measured by
# continuing the trained teacher of checkpoints/dereco_seed0 (stage1.pt) for 10 iterations on the train scenario
# (32 environments, same seed for each rule; `hybrid-transport bench step_size --json`): the constant rate gave a
# median update KL of 0.034 (every iteration above 0.02) and clip fraction 0.23; the adaptive rate 0.018 (3 of 10
# above 0.02, the first ones, before it had fallen from 5e-4 to 2.2e-4) and 0.14; a target-KL stop at 0.02 with
# the constant rate 0.026 (all above 0.02) and 0.18 while discarding 54 % of the epochs (2.3 of 5 run); rsl_rl's
# per-minibatch rule (before this project's per-update form) gave a median minibatch KL of 0.014 but swung the
# rate between 6.6e-5 and 2.2e-4.
# The floor on the log-std (sigma >= exp(-2.5) = 0.08) keeps exploration from vanishing, as rsl_rl's minimum
# std does; the shipped run's std had fallen to about 0.13 on its own.
TRAIN_MAPPO = PPOSettings(rollout_length=100, ppo_epochs=5, num_minibatches=4, entropy_coef=0.0,
                          lr_schedule="kl_adaptive", kl_target=0.01, min_log_std=-2.5)

#: torch intra-op threads of a training run and of the learning side's diagnostics and benchmarks (not an
#: experiment key: it changes a run's speed, not its result). The environment's physics already runs on 2 MuJoCo
#: threads and its safety filter in this Python thread; the networks (128 units) are small. Measured on the train
#: scenario (32 envs) with the machine otherwise idle, 2 torch threads make an update 0.19-0.24 s instead of
#: 0.30-0.39 s (5-10 % of an iteration) and rollouts no faster (0.94-1.26 s against 1.05-1.07 s per 3200 steps).
#: With other jobs on the 2 cores, a second thread turns into a loss: fitting a stage-2 encoder took 2.6 s with 2
#: threads against 1.1 s with 1, the tiny three-stage run of tests/test_stages.py 14 s against 2 s. One thread it is.
TRAIN_TORCH_THREADS = 1


@dataclass(frozen=True)
class BudgetSection:
    #: MAPPO environment steps of one run (DeReCo: stage 1 + stage 3; stage 2 collects on top)
    steps: int = field(default=5_600_000, metadata=bounded(1, 10**12))
    #: DeReCo: share of ``steps`` given to stage 3
    stage3_fraction: float = field(default=0.15, metadata=bounded(0.0, 0.99, lo_open=True))
    #: parallel environments; 0: the scenario's sim.num_envs
    num_envs: int = field(default=0, metadata=bounded(0, 4096))
    #: iterations between checkpoints of the running stage
    checkpoint_every: int = field(default=10, metadata=bounded(1, 100_000))


@dataclass(frozen=True)
class ModelSection:
    # Initial log-std of the actor's Gaussian, -1.6 (sigma = 0.2) instead of the reference's 0: measured with
    # `hybrid-transport bench noise` (scripted controller with Gaussian noise on its executed commands), sigma = 0.1
    # on all six action dimensions brings its success from 1.00 to 0.81, sigma = 0.3 on the base alone to 0.08; a
    # policy exploring with sigma = 1 shakes every grasp loose.
    init_log_std: float = field(default=-1.6, metadata=bounded(-10.0, 2.0))
    #: standardize the actor's and the critic's inputs with running statistics (learning/ppo/input_norm.py)
    normalize_inputs: bool = True


#: controllers that may record expert start states (model-based, needing no trained checkpoint)
EXPERT_START_CONTROLLERS = ("oracle", "adaptive")


@dataclass(frozen=True)
class ExpertStartsSection:
    # Share of the episodes of a MAPPO stage trained from scratch (the end-to-end baselines, recurrent ones included,
    # and DeReCo stage 1) that start from states along an expert's successful episodes
    # (learning/dereco/expert_starts.py).
    # With 0.5, the init log-std above and the squeeze-based grasp reward, the stage-1 policy of
    # checkpoints/dereco_seed0 succeeded in 0.90 of 30 deterministic seen-object episodes after 1.7 M steps; without
    # them, none in 6.4 M (and MAPPO w/o PI + LSTM none in 3.1 M: see learning/dereco/stages.py).
    fraction: float = field(default=0.5, metadata=bounded(0.0, 1.0))
    #: episodes of the expert recorded for the start states
    episodes: int = field(default=64, metadata=bounded(1, 100_000))
    #: the model-based controller whose successful episodes give the start states: "oracle" (told the object: it
    #: grasps where the object is held, first time), "adaptive" (blind until contact: its probe-and-regrasp
    #: episodes hold the states a teacher acting on the prior until contact passes through, an air close, a
    #: regrasp inwards or along the object)
    expert: str = field(default="oracle", metadata=one_of(*EXPERT_START_CONTROLLERS))
    #: 0: start states every 10 control steps along the expert's episodes; K > 0: at every one of the K control
    #: steps that follow the episode's first probe of the object (learning/dereco/expert_starts.py: where a robot
    #: that acted on the prior learns the object and must recover, e.g. on the board's top)
    after_probe_steps: int = field(default=0, metadata=bounded(0, 10_000))


STAGE1_SELECTIONS = ("true_priv", "contact_reveal")


@dataclass(frozen=True)
class Stage1Section:
    """DeReCo's stage 1 (the teacher) beyond the MAPPO settings."""

    #: share of the stage-1 episodes whose actor sees the prior mean p for its first steps, then the true p
    #: (learning/dereco/delayed_privilege.py): a teacher that has acted without the object's identity, as its student
    #: must before contact; 0: the actor always sees p
    delayed_priv_fraction: float = field(default=0.0, metadata=bounded(0.0, 1.0))
    #: when the actor gets p: "random", after a stretch k uniform in {1, ..., delayed_priv_max_steps} control
    #: steps; "contact", from the first step a hand probes the object (hybrid_transport/task/informative_contact.py)
    delayed_priv_reveal: str = field(default="random", metadata=one_of(*REVEAL_RULES))
    #: the withheld stretch's longest draw under reveal = "random" (control steps)
    delayed_priv_max_steps: int = field(default=120, metadata=bounded(1, 100_000))
    #: a stage-1 checkpoint (stage1.pt or stage1_best.pt; repository-relative or absolute) whose actor, critic and
    #: value normalizer start this stage 1 instead of a fresh initialization (optimizers start afresh); "": none
    init_from: str = ""
    #: which held-out success keeps the stage-1 iterate: the teacher's with the true p from the first step
    #: ("true_priv", Table I's), or given the prior E[p] until a hand probes the object ("contact_reveal": what
    #: the student can know, so the teacher it inherits is the best one in the student's information regime)
    select: str = field(default="true_priv", metadata=one_of(*STAGE1_SELECTIONS))


STAGE2_READOUTS = ("embedding", "privileged")
STAGE2_TARGETS = ("true", "shown")


@dataclass(frozen=True)
class Stage2Section:
    #: episodes of the stage-1 policy collected for the encoder
    episodes: int = field(default=256, metadata=bounded(2, 1_000_000))
    epochs: int = field(default=40, metadata=bounded(1, 100_000))
    #: robot sequences per Adam step
    batch_size: int = field(default=32, metadata=bounded(1, 100_000))
    lr: float = field(default=1e-3, metadata=bounded(0.0, 1.0, lo_open=True))
    #: share of the episodes held out for validation (whole episodes)
    validation_fraction: float = field(default=0.1, metadata=bounded(0.0, 0.9, lo_open=True))
    # "embedding": the LSTM's read-out predicts g (the paper); "privileged": it predicts p, which then goes through
    # the frozen stage-1 encoder layer (learning/ppo/networks.py, PrivilegedLSTMEncoder). Measured with
    # `hybrid-transport bench encoder --json` (256 episodes of the shipped teacher, 40 epochs): validation error
    # over the trivial predictor's 0.64 for "embedding" (first 40 steps 0.84), 0.24 for "privileged" (0.70).
    readout: str = field(default="privileged", metadata=one_of(*STAGE2_READOUTS))
    #: the first steps of an episode (where grasps are decided), whose errors are reported apart
    early_steps: int = field(default=40, metadata=bounded(1, 100_000))
    #: rounds of relabelled student rollouts (learning/dereco/stage2.py), ``episodes`` more episodes each; 0: none
    dagger_rounds: int = field(default=0, metadata=bounded(0, 100))
    #: what each step's target embeds: the true p ("true", Table I's), or the p the teacher is shown when it acts
    #: as its student must, the prior E[p] until a hand probes the object and the true p after ("shown": the
    #: collection runs under contact reveal, learning/dereco/delayed_privilege.py)
    targets: str = field(default="true", metadata=one_of(*STAGE2_TARGETS))


@dataclass(frozen=True)
class Stage3Section:
    # Fine-tuning starts at a fifth of the stage-1 rate and warms up. Measured by resuming stage 3 of
    # checkpoints/dereco_seed0 (its stage1.pt and stage2.pt, shipped_dereco_seed0.toml with budget.steps =
    # 224000: 10 iterations of 32 environments): the shipped settings (constant 5e-4, no warm-up) gave update
    # KLs of 0.042 on the first iteration and 0.028 median, clip fraction 0.22; actor_lr 1e-4 with a 5-iteration
    # warm-up and the KL-adaptive rate 0.004 and 0.007, clip fraction 0.07.
    #: the actor's and the critic's learning rates of the fine-tuning (the mappo table's schedule applies)
    actor_lr: float = field(default=1e-4, metadata=bounded(0.0, 1.0, lo_open=True))
    critic_lr: float = field(default=5e-4, metadata=bounded(0.0, 1.0, lo_open=True))
    #: iterations over which the actor's learning rate ramps up from 0 (the critic trains at its full rate
    #: from the start, so that it adapts to the new encoder before the actor moves)
    warmup_iterations: int = field(default=5, metadata=bounded(0, 100_000))
    #: iterations over which the actor's representation is blended from the teacher's embedding to the
    #: encoder's, g = (1 - beta) g_teacher + beta g_encoder, beta rising linearly to 1; 0: a hard swap
    blend_iterations: int = field(default=0, metadata=bounded(0, 100_000))
    # Exploration and step size left for the fine-tuning: stage 1's log-std falls towards -2 (sigma 0.12) and its KL
    # rule held the actor's rate near 6.6e-5 for most of Table I's runs, little room for a new regrasp.
    #: the actor's log-std when stage 3 starts (None: stage 1's)
    init_log_std: float | None = field(default=None, metadata=bounded(-5.0, 1.0))
    #: the log-std's floor during stage 3 (None: the mappo table's min_log_std)
    min_log_std: float | None = field(default=None, metadata=bounded(-20.0, 2.0))
    #: the learning-rate schedule of stage 3 ("": the mappo table's; "constant" keeps actor_lr throughout)
    lr_schedule: str = field(default="", metadata=one_of("", *LR_SCHEDULES))


@dataclass(frozen=True)
class EvaluationSection:
    """Deterministic evaluation of the policy on held-out seeds of the training scenario (learning/runs/seeds.py)."""

    # Iterations between held-out evaluations of a MAPPO stage (the best one is kept); 0: no evaluation. One
    # evaluation of 16 episodes per seen object (48 episodes of 240 steps) took 4.7 s on the train scenario,
    # about 3.6 iterations' worth (1.3 s per 3200-step iteration, `hybrid-transport bench train`): every 40
    # iterations costs about 9 % of the training time.
    every: int = field(default=40, metadata=bounded(0, 100_000))
    #: episodes per object of each evaluation during training
    trials: int = field(default=16, metadata=bounded(1, 100_000))
    #: episodes per object of the end-of-stage comparison of best and last, and of the stage-2 report
    final_trials: int = field(default=50, metadata=bounded(1, 100_000))


_SECTIONS: dict[str, tuple[type, Any]] = {
    "budget": (BudgetSection, BudgetSection()),
    "mappo": (PPOSettings, TRAIN_MAPPO),
    "model": (ModelSection, ModelSection()),
    "expert_starts": (ExpertStartsSection, ExpertStartsSection()),
    "stage1": (Stage1Section, Stage1Section()),
    "stage2": (Stage2Section, Stage2Section()),
    "stage3": (Stage3Section, Stage3Section()),
    "evaluation": (EvaluationSection, EvaluationSection()),
}
DOMAIN_RANDOMIZATION = "domain_randomization"


def default_settings() -> dict[str, Any]:
    """Every section setting at its default, keyed as run.json keys them (``stage1.delayed_priv_fraction``)."""
    return {f"{name}.{key}": value for name, (_, default) in _SECTIONS.items()
            for key, value in dataclasses.asdict(default).items()}
_TOP_LEVEL = ("name", "description", "scenario", "methods", "seeds", DOMAIN_RANDOMIZATION)


@dataclass(frozen=True)
class Experiment:
    """A validated experiment; build one with :func:`load_experiment` or :func:`parse_experiment`."""

    name: str
    scenario: str  # the training scenario file: relative to the shipped scenarios/ folder, or absolute
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    description: str = ""
    budget: BudgetSection = field(default_factory=BudgetSection)
    mappo: PPOSettings = TRAIN_MAPPO
    model: ModelSection = field(default_factory=ModelSection)
    expert_starts: ExpertStartsSection = field(default_factory=ExpertStartsSection)
    stage1: Stage1Section = field(default_factory=Stage1Section)
    stage2: Stage2Section = field(default_factory=Stage2Section)
    stage3: Stage3Section = field(default_factory=Stage3Section)
    evaluation: EvaluationSection = field(default_factory=EvaluationSection)
    #: the training environment's domain randomization; None: none
    domain_randomization: DomainRandomizationSettings | None = None
    source: str = field(default="", compare=False)  # the file it was read from

    @property
    def scenario_path(self) -> Path:
        """The scenario file (relative names are in ``scenarios/``, so that a copy of the file in a run folder
        names the same scenario)."""
        return (scenarios_dir() / self.scenario).resolve()

    @property
    def deployment_path(self) -> Path | None:
        """The scenario file of ``domain_randomization.deployment`` (in ``scenarios/`` or absolute), None if none."""
        randomization = self.domain_randomization
        if randomization is None or not randomization.deployment:
            return None
        return (scenarios_dir() / randomization.deployment).resolve()

    @property
    def init_from_path(self) -> Path | None:
        """The checkpoint of ``stage1.init_from`` (absolute, or relative to the repository root), None if none."""
        path = self.stage1.init_from
        if not path:
            return None
        return Path(path) if Path(path).is_absolute() else data_root() / path

    def load_scenario(self) -> Scenario:
        """The training scenario: the ``scenario`` file, with the deployment's chain and sensors if one is named
        (:func:`hybrid_transport.config.scenario.with_deployment`)."""
        scenario = load_scenario(self.scenario_path)
        deployment = self.deployment_path
        return scenario if deployment is None else with_deployment(scenario, load_scenario(deployment))

    def content(self) -> dict[str, Any]:
        """The validated settings as plain data (what run.json records and the digest hashes); no
        ``domain_randomization`` entry without the section."""
        record = dataclasses.asdict(self)
        record.pop("source")
        record.pop(DOMAIN_RANDOMIZATION)
        if self.domain_randomization is not None:
            record[DOMAIN_RANDOMIZATION] = self.domain_randomization.content()
        record["methods"], record["seeds"] = list(self.methods), list(self.seeds)
        return record

    def digest(self) -> str:
        """sha256 of :meth:`content` in canonical JSON."""
        return hashlib.sha256(json.dumps(self.content(), sort_keys=True).encode()).hexdigest()

    def runs(self) -> list[tuple[str, int]]:
        """The (method, seed) grid of a sweep over this experiment, seed-major
        (:func:`learning.experiments.sweep.sweep_runs`)."""
        return [(method, seed) for seed in self.seeds for method in self.methods]

    def stage_steps(self) -> tuple[int, int]:
        """(stage-1 steps, stage-3 steps) of a DeReCo run; they add up to ``budget.steps``."""
        stage3 = int(round(self.budget.stage3_fraction * self.budget.steps))
        return self.budget.steps - stage3, stage3

    def replace(self, **changes: Any) -> Experiment:
        """A copy with sections (or top-level fields) replaced, e.g. ``replace(budget=...)``."""
        return dataclasses.replace(self, **changes)


def _string_list(value: Any, key: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise ExperimentError(f"experiment key '{key}' must be a non-empty list of strings, got {value!r}")
    return tuple(value)


def parse_domain_randomization(table: Any) -> DomainRandomizationSettings:
    """The ``[domain_randomization]`` table: ``deployment`` and the range tables of
    :data:`hybrid_transport.deploy.domain_randomization.TABLES`, each key a ``[low, high]`` list within the bounds of
    the setting it randomizes."""
    path = DOMAIN_RANDOMIZATION
    if not isinstance(table, dict):
        raise ExperimentError(f"experiment key '{path}' must be a table, got {table!r}")
    allowed = ("deployment", *TABLES)
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ExperimentError(f"unknown experiment key '{path}.{unknown[0]}'; allowed in [{path}]: "
                              f"{', '.join(allowed)}")
    deployment = table.get("deployment", "")
    if not isinstance(deployment, str):
        raise ExperimentError(f"experiment key '{path}.deployment' must be a string (a scenario file), "
                              f"got {deployment!r}")
    ranges = {name: parse_section(cls, table.get(name, {}), f"{path}.{name}") for name, cls in TABLES.items()}
    settings = DomainRandomizationSettings(deployment=deployment, **ranges)
    if not settings.deployment and not settings.ranges():
        raise ExperimentError(f"experiment key '{path}' names neither a deployment nor a range: leave the section "
                              "out to train without domain randomization")
    return settings


def parse_experiment(document: dict[str, Any], source: str = "<memory>") -> Experiment:
    """Validate a parsed TOML document into an :class:`Experiment` (nothing runs on failure)."""
    unknown = sorted(set(document) - set(_SECTIONS) - set(_TOP_LEVEL))
    if unknown:
        allowed = ", ".join(sorted(set(_SECTIONS) | set(_TOP_LEVEL)))
        raise ExperimentError(f"unknown experiment key '{unknown[0]}'; allowed at the top level: {allowed}")
    for key in ("name", "scenario"):
        if not isinstance(document.get(key), str) or not document[key]:
            raise ExperimentError(f"experiment key '{key}' must be a non-empty string, got {document.get(key)!r}")
    check_name(document["name"], "experiment key 'name'", ExperimentError)
    if not isinstance(document.get("description", ""), str):
        raise ExperimentError(f"experiment key 'description' must be a string, got {document['description']!r}")
    methods = _string_list(document.get("methods"), "methods")
    for method in methods:
        if method not in METHODS:
            raise ExperimentError(f"experiment key 'methods' names unknown method {method!r}; known: "
                                  f"{', '.join(METHODS)}")
    seeds = document.get("seeds")
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and not isinstance(s, bool)
                                                           for s in seeds):
        raise ExperimentError(f"experiment key 'seeds' must be a non-empty list of integers, got {seeds!r}")
    for seed in seeds:
        if not 0 <= seed <= MAX_RUN_SEED:
            raise ExperimentError(f"experiment key 'seeds' = {seeds!r}: each seed must be in [0, {MAX_RUN_SEED}]")
    if len(set(methods)) != len(methods) or len(set(seeds)) != len(seeds):
        raise ExperimentError("experiment keys 'methods' and 'seeds' must not repeat an entry")
    sections = {name: parse_section(cls, document.get(name, {}), name, default)
                for name, (cls, default) in _SECTIONS.items()}
    randomization = (parse_domain_randomization(document[DOMAIN_RANDOMIZATION])
                     if DOMAIN_RANDOMIZATION in document else None)
    experiment = Experiment(name=document["name"], scenario=document["scenario"], methods=methods,
                            seeds=tuple(seeds), description=document.get("description", ""), source=source,
                            domain_randomization=randomization, **sections)
    _check_cross_fields(experiment)
    return experiment


def _check_cross_fields(experiment: Experiment) -> None:
    mappo = experiment.mappo
    stage3 = experiment.stage3
    if mappo.rollout_length % mappo.chunk_length != 0 and any(get_method(m).actor_recurrent for m in
                                                              experiment.methods):
        raise ExperimentError(f"experiment key 'mappo.chunk_length' = {mappo.chunk_length} must divide "
                              f"'mappo.rollout_length' = {mappo.rollout_length} for the recurrent actors")
    if mappo.lr_schedule == "kl_adaptive" and not mappo.min_lr <= stage3.actor_lr <= mappo.max_lr:
        raise ExperimentError(f"experiment key 'stage3.actor_lr' = {stage3.actor_lr} must lie in "
                              f"[mappo.min_lr, mappo.max_lr] = [{mappo.min_lr}, {mappo.max_lr}] with kl_adaptive")


def parse_override(text: str) -> tuple[list[str], Any]:
    """``section.key=value`` (value in TOML syntax; a bare word is a string) as (key path, value)."""
    key, separator, value = text.partition("=")
    path = key.strip().split(".")
    if not separator or not all(path):
        raise ExperimentError(f"override {text!r} must read section.key=value, e.g. mappo.actor_lr=3e-4")
    try:
        parsed = tomllib.loads(f"value = {value.strip()}")["value"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    except RecursionError:
        raise ExperimentError(f"override {key.strip()!r}: the value nests arrays or tables too deep to parse: "
                              f"allowed at most {MAX_NESTING} levels") from None
    check_document([path, parsed], ExperimentError, f"override {key.strip()!r}")
    return path, parsed


def apply_overrides(document: dict[str, Any], overrides: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """A copy of ``document`` with each ``section.key=value`` override set (validated afterwards)."""
    document = copy.deepcopy(document)
    for text in overrides:
        path, value = parse_override(text)
        table = document
        for part in path[:-1]:
            table = table.setdefault(part, {})
            if not isinstance(table, dict):
                raise ExperimentError(f"override {text!r}: experiment key '{part}' is not a table")
        table[path[-1]] = value
    return document


def load_experiment(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Experiment:
    """Read and validate an experiment TOML file, with ``section.key=value`` overrides applied first."""
    path = Path(path)
    document = read_toml(path, ExperimentError, "experiment")
    experiment = parse_experiment(apply_overrides(document, overrides), source=str(path))
    if not experiment.scenario_path.is_file():
        raise ExperimentError(f"experiment key 'scenario' = {experiment.scenario!r}: no file "
                              f"{experiment.scenario_path}")
    if experiment.init_from_path is not None and not experiment.init_from_path.is_file():
        raise ExperimentError(f"experiment key 'stage1.init_from' = {experiment.stage1.init_from!r}: no file "
                              f"{experiment.init_from_path}")
    if experiment.domain_randomization is not None:
        _check_domain_randomization(experiment)
    return experiment


def _check_domain_randomization(experiment: Experiment) -> None:
    """The deployment file exists and every range randomizes something the training scenario has."""
    deployment = experiment.deployment_path
    if deployment is not None and not deployment.is_file():
        raise ExperimentError(f"experiment key '{DOMAIN_RANDOMIZATION}.deployment' = "
                              f"{experiment.domain_randomization.deployment!r}: no file {deployment}")
    scenario = experiment.load_scenario()
    try:
        check_applies(experiment.domain_randomization, scenario, DOMAIN_RANDOMIZATION)
    except InputError as error:
        lent = f" (chain and sensors of {experiment.domain_randomization.deployment})" if deployment else ""
        raise ExperimentError(f"experiment key {error}{lent}") from None
