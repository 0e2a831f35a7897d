"""The DeReCo stages and the resumable training runs, on tiny budgets (2 environments, 1-second episodes)."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.paths import scenarios_dir
from learning.dereco.delayed_privilege import DelayedPrivilege
from learning.dereco.stage3 import BlendedEncoder
from learning.dereco.stages import RunOutcome, run_experiment, train
from learning.ppo.mappo import MAPPOTrainer
from learning.runs.checkpoints import load_checkpoint
from learning.runs.experiment import (
    BudgetSection,
    EvaluationSection,
    ExpertStartsSection,
    Stage1Section,
    Stage2Section,
    Stage3Section,
    load_experiment,
)
from learning.runs.seeds import seed_base
from learning.runs.training_log import TrainingLog, column, read_log

EPISODE_STEPS = 20
STEPS_PER_ITERATION = 2 * 10


class Killed(Exception):
    """Stands for the process being killed in the middle of an iteration."""


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def tiny_experiment(steps: int = 200, *, evaluation_every: int = 0, **sections):
    """The shipped experiment on a tiny budget. 1-second episodes are too short for the oracle to succeed, so no
    expert starts (test_expert_starts_train_stage1_only covers them on full-length episodes)."""
    experiment = load_experiment(scenarios_dir() / "experiments" / "dereco.toml")
    changes = dict(
        budget=BudgetSection(steps=steps, stage3_fraction=0.2, num_envs=2, checkpoint_every=1),
        mappo=dataclasses.replace(experiment.mappo, rollout_length=10, ppo_epochs=2, num_minibatches=2),
        expert_starts=ExpertStartsSection(fraction=0.0),
        stage2=dataclasses.replace(experiment.stage2, episodes=4, epochs=3, batch_size=4, early_steps=5,
                                   dagger_rounds=0),
        stage3=dataclasses.replace(experiment.stage3, warmup_iterations=1),
        evaluation=EvaluationSection(every=evaluation_every, trials=1, final_trials=1),
    )
    changes.update(sections)
    return experiment.replace(**changes)


@pytest.fixture(scope="module")
def tiny_scenario():
    scenario = load_scenario(scenarios_dir() / "train.toml")
    return scenario.replace(task=dataclasses.replace(scenario.task, episode_seconds=EPISODE_STEPS * 0.05),
                            sim=dataclasses.replace(scenario.sim, num_envs=2))


@pytest.fixture(scope="module")
def dereco_run(tiny_scenario, tmp_path_factory):
    """Stage 1: 160 steps (8 iterations), stage 3: 40 (2), held-out evaluation every 4 iterations."""
    run_dir = tmp_path_factory.mktemp("dereco")
    return run_dir, train(tiny_scenario, tiny_experiment(evaluation_every=4), run_dir, method="dereco", seed=0,
                          progress=False)


def kill_at(monkeypatch, should_kill):
    """Make MAPPOTrainer.train_iteration raise Killed when should_kill(trainer) holds at its start."""
    original = MAPPOTrainer.train_iteration

    def train_iteration(self):
        if should_kill(self):
            raise Killed
        return original(self)

    monkeypatch.setattr(MAPPOTrainer, "train_iteration", train_iteration)


def record_first_iteration(monkeypatch) -> list[int]:
    """Patch train_iteration to record the trainer's iteration counter at every call."""
    seen: list[int] = []
    original = MAPPOTrainer.train_iteration

    def train_iteration(self):
        seen.append(self.iteration)
        return original(self)

    monkeypatch.setattr(MAPPOTrainer, "train_iteration", train_iteration)
    return seen


def test_three_stages_run_end_to_end(dereco_run):
    run_dir, policy_path = dereco_run
    assert policy_path == run_dir / "policy.pt"
    stage1_log, stage3_log = read_log(run_dir / "stage1_log.csv"), read_log(run_dir / "stage3_log.csv")
    assert column(stage1_log, "iteration").tolist() == [1, 2, 3, 4, 5, 6, 7, 8]
    assert column(stage3_log, "iteration").tolist() == [1, 2]
    assert column(read_log(run_dir / "stage2_log.csv"), "epoch").tolist() == [1, 2, 3]
    assert np.isfinite(column(stage1_log, "tracking_reward")).all()
    # held-out success is logged at the evaluation iterations (4 and 8) only
    held_out = column(stage1_log, "held_out_success")
    assert np.isfinite(held_out[[3, 7]]).all() and np.isnan(np.delete(held_out, [3, 7])).all()
    # beside every held-out evaluation, the machine's speed at that time (raw mujoco.rollout, env-steps/s)
    calibration = column(stage1_log, "calibration_raw_rollout_steps_per_s")
    assert (calibration[[3, 7]] > 0).all() and np.isnan(np.delete(calibration, [3, 7])).all()
    # stage 3's actor learning rate ramps up over its warm-up iteration: 1/2 of the rate, then all of it
    lr = column(stage3_log, "actor_lr")
    assert lr[0] < lr[1]

    stage1, stage2, policy = (load_checkpoint(run_dir / name) for name in ("stage1.pt", "stage2.pt", "policy.pt"))
    assert stage1["actor_spec"]["uses_priv"] and not stage1["actor_spec"]["recurrent"]
    assert policy["stage"] == "stage3"
    assert not policy["actor_spec"]["uses_priv"] and policy["actor_spec"]["recurrent"]
    assert policy["actor_spec"]["privileged_readout"] and policy["actor_spec"]["normalize_inputs"]
    assert "trainer" not in policy  # the shipped policy is lean
    assert stage2["env_steps"] == 4 * EPISODE_STEPS  # 4 complete episodes of 20 steps were collected
    # stage 1 spent 160 steps whichever iterate was kept; the kept stage-3 iterate is at 20 or 40
    assert stage1["stage_env_steps"] == 160
    assert policy["total_env_steps"] == 160 + 4 * EPISODE_STEPS + policy["env_steps"]
    assert policy["provenance"]["scenario"]["path"] == "scenarios/train.toml"
    assert policy["provenance"]["experiment"]["path"] == "scenarios/experiments/dereco.toml"


def test_stage2_reports_the_encoder_against_the_trivial_predictor(dereco_run):
    run_dir, _ = dereco_run
    losses = load_checkpoint(run_dir / "stage2.pt")["losses"]
    for key in ("validation_loss", "trivial_loss", "mean_target_loss", "early_validation_loss", "early_trivial_loss"):
        assert np.isfinite(losses[key]) and losses[key] >= 0.0, key
    assert losses["validation_loss"] <= losses["initial_validation_loss"]  # best epoch kept, never worse than init
    assert losses["loss_ratio_to_trivial"] == pytest.approx(losses["validation_loss"] / losses["trivial_loss"])
    report = json.loads((run_dir / "stage2_report.json").read_text())
    assert report["losses"] == pytest.approx(losses)
    # the pipeline's report: teacher with true and mean p, and the new encoder before fine-tuning, same episodes
    pipeline = report["pipeline"]
    for name in ("teacher", "teacher_mean_priv", "teacher_prior_priv", "teacher_contact_priv",
                 "encoder_before_finetuning"):
        assert pipeline[name]["episodes"] == 3 and 0.0 <= pipeline[name]["success"] <= 1.0
    assert "stage 2 (privileged read-out): validation MSE" in (run_dir / "run.log").read_text()
    # ... and on the student's own rollouts, whose actions the teacher did not choose
    probe = report["student_rollouts"]
    assert probe["loss_ratio_to_trivial"] == pytest.approx(probe["loss"] / probe["trivial_loss"])
    assert probe["early_loss"] >= 0.0 and probe["early_trivial_loss"] > 0.0
    assert "encoder on the student's own rollouts" in (run_dir / "run.log").read_text()


def test_best_and_last_are_kept_evaluated_and_the_choice_logged(dereco_run):
    run_dir, _ = dereco_run
    for stage in ("stage1", "stage3"):
        best = load_checkpoint(run_dir / f"{stage}_best.pt")
        assert best["held_out"]["episodes"] == 3 and "trainer" in best  # stage 3 starts from its critic
        selection = json.loads((run_dir / f"{stage}_selection.json").read_text())
        assert selection["kept"] in ("best", "last")
        assert selection["best"]["iteration"] == best["iteration"]
        assert selection["last"]["iteration"] == {"stage1": 8, "stage3": 2}[stage]
        assert {"success", "final_error_m", "per_object"} <= set(selection["last"]["final"])
    policy = load_checkpoint(run_dir / "policy.pt")
    assert policy["iteration"] == json.loads((run_dir / "stage3_selection.json").read_text())["kept_iteration"]
    assert "kept the" in (run_dir / "run.log").read_text()


def test_tensorboard_logs_beside_the_csv(dereco_run, tiny_scenario):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir, _ = dereco_run
    events = EventAccumulator(str(run_dir / "tensorboard" / "stage1"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"train/tracking_reward", "train/success", "loss/policy_loss", "loss/value_loss", "loss/entropy",
            "ppo/approx_kl", "ppo/clip_fraction", "ppo/actor_lr", "speed/env_steps_per_s",
            "held_out/success"} <= tags
    assert {f"held_out/success_{name}" for name in tiny_scenario.objects.names} <= tags  # each object's too
    assert "stage1 iteration 4: held-out success" in (run_dir / "run.log").read_text()
    assert [e.step for e in events.Scalars("loss/value_loss")] == [20 * i for i in range(1, 9)]
    stage2 = EventAccumulator(str(run_dir / "tensorboard" / "stage2"))
    stage2.Reload()
    assert {"loss/validation_loss", "held_out/trivial_loss"} <= set(stage2.Tags()["scalars"])


def test_stage3_leaves_the_frozen_encoder_bit_identical_while_the_policy_changes(dereco_run):
    run_dir, _ = dereco_run
    stage1, stage2, latest = (load_checkpoint(run_dir / name) for name in ("stage1.pt", "stage2.pt", "latest.pt"))
    actor = latest["actor"]
    for key, value in stage2["encoder"].items():
        assert torch.equal(actor[f"encoder.{key}"], value), key
    # the privileged read-out's output layer is the teacher's encoder layer
    for key in ("weight", "bias"):
        assert torch.equal(actor[f"encoder.layer.layer.{key}"], stage1["actor"][f"encoder.layer.{key}"])
    shared = [k for k in actor if not k.startswith("encoder.")]
    assert shared and all(k in stage1["actor"] for k in shared)  # trunk, obs layer, mean, log_std: from stage 1
    assert any(not torch.equal(actor[k], stage1["actor"][k]) for k in shared)  # ... and fine-tuned
    assert torch.equal(actor["obs_norm.running_mean"], stage1["actor"]["obs_norm.running_mean"])  # frozen too
    critic3, critic1 = latest["trainer"]["critic"], stage1["trainer"]["critic"]
    assert critic3.keys() == critic1.keys()
    assert any(not torch.equal(critic3[k], critic1[k]) for k in critic1)


def test_every_checkpoint_loads_with_weights_only(dereco_run):
    run_dir, _ = dereco_run
    files = sorted(run_dir.glob("*.pt"))
    assert [f.name for f in files] == ["latest.pt", "policy.pt", "stage1.pt", "stage1_best.pt", "stage2.pt",
                                       "stage3_best.pt"]
    for file in files:
        assert isinstance(torch.load(file, weights_only=True), dict)


def test_finished_run_is_not_retrained(dereco_run, tiny_scenario, monkeypatch):
    run_dir, policy_path = dereco_run
    seen = record_first_iteration(monkeypatch)
    assert train(tiny_scenario, tiny_experiment(evaluation_every=4), run_dir, method="dereco", seed=0,
                 progress=False) == policy_path
    assert seen == []


def test_resume_after_a_kill_continues_from_the_checkpoint(tiny_scenario, tmp_path, monkeypatch):
    experiment = tiny_experiment(6 * STEPS_PER_ITERATION, evaluation_every=2,
                                 budget=BudgetSection(steps=120, num_envs=2, checkpoint_every=2))
    kill_at(monkeypatch, lambda trainer: trainer.iteration == 3)  # killed during iteration 4
    with pytest.raises(Killed):
        train(tiny_scenario, experiment, tmp_path, method="mappo_wo_pi", seed=0, progress=False)
    # Iterations 1-3 were logged, the last checkpoint is from iteration 2.
    assert column(read_log(tmp_path / "mappo_log.csv"), "iteration").tolist() == [1, 2, 3]
    checkpoint = load_checkpoint(tmp_path / "latest.pt")
    assert checkpoint["iteration"] == 2 and checkpoint["trainer"]["actor_lr"] > 0.0
    monkeypatch.undo()

    seen = record_first_iteration(monkeypatch)
    policy = load_checkpoint(train(tiny_scenario, experiment, tmp_path, method="mappo_wo_pi", seed=0,
                                   progress=False))
    assert seen == [2, 3, 4, 5]  # continued from the checkpoint, not from scratch
    log = read_log(tmp_path / "mappo_log.csv")
    assert column(log, "iteration").tolist() == [1, 2, 3, 4, 5, 6]  # iteration 3 once, from the resumed run
    assert column(log, "env_steps").tolist() == [STEPS_PER_ITERATION * i for i in range(1, 7)]
    assert policy["iteration"] in (2, 4, 6)  # an evaluated iterate: the best or the last


def test_dereco_resumes_from_the_last_finished_stage(tiny_scenario, tmp_path, monkeypatch):
    experiment = tiny_experiment(budget=BudgetSection(steps=100, stage3_fraction=0.4, num_envs=2, checkpoint_every=1))
    kill_at(monkeypatch, lambda trainer: trainer.config.freeze_actor_encoder and trainer.iteration == 1)
    with pytest.raises(Killed):
        train(tiny_scenario, experiment, tmp_path, method="dereco", seed=0, progress=False)
    stage1_bytes = (tmp_path / "stage1.pt").read_bytes()
    stage2_bytes = (tmp_path / "stage2.pt").read_bytes()
    assert load_checkpoint(tmp_path / "latest.pt")["stage"] == "stage3"
    monkeypatch.undo()

    seen = record_first_iteration(monkeypatch)
    train(tiny_scenario, experiment, tmp_path, method="dereco", seed=0, progress=False)
    assert seen == [1]  # only stage 3's second iteration ran again
    assert (tmp_path / "stage1.pt").read_bytes() == stage1_bytes
    assert (tmp_path / "stage2.pt").read_bytes() == stage2_bytes
    assert column(read_log(tmp_path / "stage3_log.csv"), "iteration").tolist() == [1, 2]


def test_run_experiment_trains_then_skips_a_finished_run(tiny_scenario, tmp_path, monkeypatch):
    experiment = tiny_experiment(STEPS_PER_ITERATION)
    monkeypatch.setattr(type(experiment), "load_scenario", lambda self: tiny_scenario)
    first = run_experiment(experiment, "mappo_w_pi", 1, tmp_path)
    assert first == RunOutcome(tmp_path / "mappo_w_pi_seed1", tmp_path / "mappo_w_pi_seed1" / "policy.pt", "trained")
    assert load_checkpoint(first.policy)["training_seed_ranges"][0][0] == seed_base(1)
    seen = record_first_iteration(monkeypatch)
    assert run_experiment(experiment, "mappo_w_pi", 1, tmp_path).status == "skipped" and seen == []


def test_log_resume_drops_later_rows_and_a_row_torn_by_a_kill(tmp_path):
    log = TrainingLog(tmp_path / "log.csv", ("iteration", "loss"), key="iteration")
    log.open(resume_after=0)
    for iteration in (1, 2, 3):
        log.append({"iteration": iteration, "loss": 0.5})
    with open(tmp_path / "log.csv", "a") as stream:
        stream.write("1")  # the first characters of row 12, where the kill struck
    log.open(resume_after=2)
    assert [row["iteration"] for row in read_log(tmp_path / "log.csv")] == ["1", "2"]
    log.open(resume_after=0)
    assert read_log(tmp_path / "log.csv") == []


def test_a_resumed_run_must_use_the_same_settings(tiny_scenario, tmp_path):
    experiment = tiny_experiment(STEPS_PER_ITERATION)
    train(tiny_scenario, experiment, tmp_path, method="mappo_w_pi", seed=0, progress=False)
    with pytest.raises(ValueError, match="seed"):
        train(tiny_scenario, experiment, tmp_path, method="mappo_w_pi", seed=1, progress=False)
    changed = experiment.replace(mappo=dataclasses.replace(experiment.mappo, kl_target=0.02))
    with pytest.raises(ValueError, match="mappo.kl_target"):
        train(tiny_scenario, changed, tmp_path, method="mappo_w_pi", seed=0, progress=False)
    # the stages' settings are DeReCo's: an end-to-end run may change them, a DeReCo run may not
    restaged = experiment.replace(stage1=dataclasses.replace(experiment.stage1, delayed_priv_reveal="contact"))
    train(tiny_scenario, restaged, tmp_path, method="mappo_w_pi", seed=0, progress=False)
    from learning.dereco.methods import get_method
    from learning.dereco.stages import FREE_SETTINGS, free_settings

    record = json.loads((tmp_path / "run.json").read_text())
    assert free_settings(get_method("dereco"), record) == FREE_SETTINGS
    assert "stage1.delayed_priv_reveal" in free_settings(get_method("mappo_wo_pi"), record)
    assert "mappo.kl_target" not in free_settings(get_method("mappo_wo_pi"), record)


def test_blend_moves_from_the_teacher_to_the_encoder(tiny_scenario, tmp_path):
    experiment = tiny_experiment(budget=BudgetSection(steps=100, stage3_fraction=0.6, num_envs=2),
                                 stage3=Stage3Section(blend_iterations=2, warmup_iterations=0))
    policy = load_checkpoint(train(tiny_scenario, experiment, tmp_path, method="dereco", seed=0, progress=False))
    assert column(read_log(tmp_path / "stage3_log.csv"), "blend_weight").tolist() == [0.0, 0.5, 1.0]
    latest = load_checkpoint(tmp_path / "latest.pt")
    assert any(key.startswith("encoder.teacher.") for key in latest["trainer"]["actor"])  # trained blended
    assert not any(key.startswith("encoder.teacher.") for key in policy["actor"])  # shipped encoder-only
    from learning.policy_controller import PolicyController

    assert not isinstance(PolicyController(policy).actor.encoder, BlendedEncoder)


def test_recurrent_baselines_train_from_expert_starts_too(tmp_path):
    """An LSTM baseline's episodes start from expert states as the feed-forward ones do (its zero hidden state at
    such a start is a recorded start like any other); the run records their seeds."""
    from learning.dereco.stages import expert_start_seed_range

    scenario = load_scenario(scenarios_dir() / "train.toml")  # full-length episodes: the oracle must succeed
    experiment = tiny_experiment(budget=BudgetSection(steps=STEPS_PER_ITERATION, num_envs=2),
                                 expert_starts=ExpertStartsSection(fraction=1.0, episodes=2))
    policy = load_checkpoint(train(scenario, experiment, tmp_path, method="mappo_wo_pi_lstm", seed=0,
                                   progress=False))
    assert policy["actor_spec"]["recurrent"]
    assert list(expert_start_seed_range(seed_base(0))) in policy["training_seed_ranges"]


def test_expert_starts_train_stage1_only(tmp_path):
    """Stage 1 trains from expert start states (its seeds are recorded); stages 2 and 3 start every episode at home."""
    from learning.dereco.stages import expert_start_seed_range

    scenario = load_scenario(scenarios_dir() / "train.toml")  # full-length episodes: the oracle must succeed
    experiment = tiny_experiment(budget=BudgetSection(steps=2 * STEPS_PER_ITERATION, stage3_fraction=0.5,
                                                      num_envs=2),
                                 expert_starts=ExpertStartsSection(fraction=1.0, episodes=2),
                                 stage2=Stage2Section(episodes=2, epochs=1, batch_size=4))
    experiment = experiment.replace(model=dataclasses.replace(experiment.model, init_log_std=-1.0))
    train(scenario, experiment, tmp_path, method="dereco", seed=0, progress=False)
    stage1 = load_checkpoint(tmp_path / "stage1.pt")
    assert list(expert_start_seed_range(seed_base(0))) in stage1["training_seed_ranges"]
    assert torch.allclose(stage1["actor"]["log_std"], torch.full((6,), -1.0), atol=0.01)  # 4 Adam steps: near -1
    stage2 = load_checkpoint(tmp_path / "stage2.pt")
    assert stage2["env_steps"] == 2 * scenario.episode_steps  # whole episodes from the initial state


def test_the_same_seed_gives_the_same_numbers(tiny_scenario, tmp_path):
    experiment = tiny_experiment(2 * STEPS_PER_ITERATION, evaluation_every=1)
    policies = [load_checkpoint(train(tiny_scenario, experiment, tmp_path / name, method="mappo_wo_pi", seed=3,
                                      progress=False)) for name in ("a", "b")]
    for key, value in policies[0]["actor"].items():
        assert torch.equal(value, policies[1]["actor"][key]), key
    logs = [read_log(tmp_path / name / "mappo_log.csv") for name in ("a", "b")]
    for name in ("mean_reward", "approx_kl", "update_kl", "actor_lr", "held_out_final_error_m"):
        assert column(logs[0], name).tolist() == column(logs[1], name).tolist(), name


def test_stage2_relabels_rollouts_of_the_student(tiny_scenario, tmp_path):
    experiment = tiny_experiment(budget=BudgetSection(steps=40, stage3_fraction=0.5, num_envs=2))
    experiment = experiment.replace(stage2=dataclasses.replace(experiment.stage2, dagger_rounds=1))
    train(tiny_scenario, experiment, tmp_path, method="dereco", seed=0, progress=False)
    stage2 = load_checkpoint(tmp_path / "stage2.pt")
    assert stage2["env_steps"] == 2 * 4 * EPISODE_STEPS  # the teacher's 4 episodes and the student's 4
    assert stage2["seed_range"][1] - stage2["seed_range"][0] == 3  # teacher, round 1, the student's probe
    assert column(read_log(tmp_path / "stage2_log.csv"), "epoch").tolist() == [1, 2, 3, 4, 5, 6]
    assert "stage 2 round 1: 8 episodes" in (tmp_path / "run.log").read_text()


def test_a_stage1_can_start_from_another_teacher_with_the_privilege_delayed(dereco_run, tiny_scenario, tmp_path):
    first_dir, _ = dereco_run
    initial = load_checkpoint(first_dir / "stage1.pt")
    experiment = tiny_experiment(budget=BudgetSection(steps=40, stage3_fraction=0.5, num_envs=2),
                                 stage1=Stage1Section(delayed_priv_fraction=1.0, delayed_priv_max_steps=5,
                                                      init_from=str(first_dir / "stage1.pt")))
    train(tiny_scenario, experiment, tmp_path, method="dereco", seed=0, progress=False)
    stage1 = load_checkpoint(tmp_path / "stage1.pt")
    # the continued teacher counts the steps of the one it started from, and so does the shipped policy
    assert stage1["init_env_steps"] == initial["stage_env_steps"]
    policy = load_checkpoint(tmp_path / "policy.pt")
    assert policy["total_env_steps"] == (initial["stage_env_steps"] + stage1["stage_env_steps"]
                                         + load_checkpoint(tmp_path / "stage2.pt")["env_steps"] + policy["env_steps"])
    assert "stage 1 starts from" in (tmp_path / "run.log").read_text()
    # a continuation of the continuation counts the whole lineage; this one reveals p at contact
    again = experiment.replace(stage1=dataclasses.replace(experiment.stage1, init_from=str(tmp_path / "stage1.pt"),
                                                          delayed_priv_reveal="contact"))
    train(tiny_scenario, again, tmp_path / "again", method="dereco", seed=0, progress=False)
    assert load_checkpoint(tmp_path / "again" / "stage1.pt")["init_env_steps"] == (
        initial["stage_env_steps"] + stage1["stage_env_steps"])
    assert json.loads((tmp_path / "again" / "run.json").read_text())["stage1.delayed_priv_reveal"] == "contact"


def test_a_run_with_domain_randomization_trains_through_it_and_evaluates_without_it(tiny_scenario, tmp_path,
                                                                                      monkeypatch):
    """DeReCo on a tiny budget with dereco_sim2real.toml's section: the training environment randomizes, the held-out
    evaluations build theirs without it, and run.json, run.log and the provenance record it."""
    from hybrid_transport.config.scenario import with_deployment
    from hybrid_transport.task.env import TransportEnv

    randomization = load_experiment(scenarios_dir() / "experiments" / "dereco_sim2real.toml").domain_randomization
    scenario = with_deployment(tiny_scenario, load_scenario(scenarios_dir() / "real_robot.toml"))
    experiment = tiny_experiment(budget=BudgetSection(steps=40, stage3_fraction=0.5, num_envs=2),
                                 evaluation_every=1).replace(domain_randomization=randomization)
    built = []
    original = TransportEnv.__init__

    def init(self, *args, domain_randomization=None, **kwargs):
        built.append(domain_randomization)
        original(self, *args, domain_randomization=domain_randomization, **kwargs)

    monkeypatch.setattr(TransportEnv, "__init__", init)
    policy = load_checkpoint(train(scenario, experiment, tmp_path, method="dereco", seed=0, progress=False))
    assert policy["stage"] == "stage3"
    assert built[0] is randomization and len(built) > 1 and all(settings is None for settings in built[1:])
    assert np.isfinite(column(read_log(tmp_path / "stage1_log.csv"), "mean_reward")).all()
    record = json.loads((tmp_path / "run.json").read_text())
    assert record["domain_randomization.deployment"] == "real_robot.toml"
    assert record["domain_randomization.latency.delay"] == [0.015, 0.06]
    assert record["domain_randomization.servo.damping"] == [0.6, 1.4]
    assert policy["provenance"]["deployment"]["path"] == "scenarios/real_robot.toml"
    assert ("domain randomization of the training environment: latency.delay U[0.015, 0.06]"
            in (tmp_path / "run.log").read_text())


def test_a_deployment_the_training_scenario_does_not_carry_is_refused(tiny_scenario, tmp_path):
    randomization = load_experiment(scenarios_dir() / "experiments" / "dereco_sim2real.toml").domain_randomization
    experiment = tiny_experiment().replace(domain_randomization=randomization)
    with pytest.raises(ValueError, match="domain_randomization.deployment"):
        train(tiny_scenario, experiment, tmp_path, method="dereco", seed=0, progress=False)
    assert not (tmp_path / "run.json").exists()


def test_a_missing_init_from_checkpoint_is_refused_by_name(tiny_scenario, tmp_path):
    experiment = tiny_experiment(stage1=Stage1Section(init_from="checkpoints/nowhere/stage1.pt"))
    with pytest.raises(ValueError, match="stage1.init_from"):
        train(tiny_scenario, experiment, tmp_path, method="dereco", seed=0, progress=False)


def test_a_finished_run_compacts_to_what_is_shipped_and_its_teacher_still_starts_another(dereco_run, tiny_scenario,
                                                                                          tmp_path):
    import shutil

    from learning.runs.checkpoints import OPTIMIZER_STATES, compact_finished_run

    first_dir, _ = dereco_run
    run_dir = tmp_path / "run"
    shutil.copytree(first_dir, run_dir)
    assert (run_dir / "latest.pt").is_file() and list(run_dir.glob("*_best.pt"))
    before = {name: load_checkpoint(run_dir / name) for name in ("stage1.pt", "policy.pt")}
    assert all(key in before["stage1.pt"]["trainer"] for key in OPTIMIZER_STATES)
    done = compact_finished_run(run_dir)
    assert "removed latest.pt" in done and "dropped the optimizer states of stage1.pt" in done
    assert not (run_dir / "latest.pt").exists() and not list(run_dir.glob("*_best.pt"))
    stage1 = load_checkpoint(run_dir / "stage1.pt")
    assert not any(key in stage1["trainer"] for key in OPTIMIZER_STATES) and "critic" in stage1["trainer"]
    for key, value in before["stage1.pt"]["actor"].items():  # the weights are untouched
        assert torch.equal(stage1["actor"][key], value)
    assert compact_finished_run(run_dir) == []  # nothing left to do
    # the compacted teacher still starts another stage 1
    experiment = tiny_experiment(budget=BudgetSection(steps=40, stage3_fraction=0.5, num_envs=2),
                                 stage1=Stage1Section(init_from=str(run_dir / "stage1.pt")))
    train(tiny_scenario, experiment, tmp_path / "next", method="dereco", seed=0, progress=False)
    assert (tmp_path / "next" / "policy.pt").is_file()
    (run_dir / "policy.pt").unlink()
    with pytest.raises(ValueError, match="only a finished run"):
        compact_finished_run(run_dir)


def test_the_hand_over_settings_select_collect_and_fine_tune_in_the_students_regime(tiny_scenario, tmp_path,
                                                                                 monkeypatch):
    """stage1.select = contact_reveal: every stage-1 held-out evaluation gives the prior until contact;
    stage2.targets = shown: the encoder's data come through a contact-reveal wrapper of every episode;
    stage3.init_log_std / min_log_std / lr_schedule: the fine-tuning starts at that exploration, keeps its floor
    and its rate."""
    from learning.dereco import stages
    from learning.runs import mappo_stage

    reveals: list[tuple[str, bool]] = []
    original_evaluate = mappo_stage.evaluate_held_out

    def evaluate_held_out(scenario, state, **kwargs):
        reveals.append((state["stage"], kwargs["reveal_on_contact"]))
        return original_evaluate(scenario, state, **kwargs)

    collection_envs = []
    original_collect = stages.collect_encoder_dataset

    def collect_encoder_dataset(env, *args, **kwargs):
        collection_envs.append(env)
        return original_collect(env, *args, **kwargs)

    monkeypatch.setattr(mappo_stage, "evaluate_held_out", evaluate_held_out)
    monkeypatch.setattr(stages, "collect_encoder_dataset", collect_encoder_dataset)
    base = tiny_experiment(evaluation_every=4)
    experiment = tiny_experiment(
        evaluation_every=4,
        stage1=dataclasses.replace(base.stage1, select="contact_reveal"),
        stage2=dataclasses.replace(base.stage2, targets="shown"),
        stage3=dataclasses.replace(base.stage3, init_log_std=-1.0, min_log_std=-1.05, lr_schedule="constant"),
    )
    train(tiny_scenario, experiment, tmp_path, method="dereco", seed=0, progress=False)
    assert {reveal for stage, reveal in reveals if stage == "stage1"} == {True}
    assert {reveal for stage, reveal in reveals if stage == "stage3"} == {False}
    assert collection_envs and all(isinstance(env, DelayedPrivilege) and env.fraction == 1.0
                                   and env.reveal == "contact" for env in collection_envs)
    stage3_log = read_log(tmp_path / "stage3_log.csv")
    log_std = column(stage3_log, "log_std_mean")
    assert log_std[0] == pytest.approx(-1.0, abs=0.05) and np.all(log_std >= -1.05 - 1e-6)
    # a constant rate: the KL rule did not move it (the warm-up's factor aside)
    assert column(stage3_log, "actor_lr")[-1] == pytest.approx(experiment.stage3.actor_lr)
