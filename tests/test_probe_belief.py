"""The belief probe: nearest training shape of a student's embedding, its summary, and its input checks."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import torch

from hybrid_transport.cli.main import main
from hybrid_transport.config.schema import InputError
from hybrid_transport.task.env_api import EnvOutput
from learning.diagnostics.belief import BeliefTracker, belief_summary, check_belief_runs
from learning.ppo.networks import Encoder, build_actor

OBS_DIM, PRIV_DIM, ACT_DIM = 27, 8, 6


class TeacherShapeEncoder(Encoder):
    """A student encoder that returns the teacher's embedding of one fixed shape: g_t = g(o_t, p_shape)."""

    def __init__(self, teacher, shape_priv: torch.Tensor) -> None:
        super().__init__()
        self.teacher_encoder, self.priv_norm, self.shape_priv = teacher.encoder, teacher.priv_norm, shape_priv
        self.out_dim, self.state_dim, self.uses_priv = teacher.encoder.out_dim, 0, False

    def forward(self, obs, priv, state, episode_starts):
        priv = self.priv_norm(self.shape_priv.expand(*obs.shape[:-1], -1))
        return self.teacher_encoder.encode(obs, priv), state


def _teacher():
    torch.manual_seed(0)
    teacher = build_actor(OBS_DIM, PRIV_DIM, ACT_DIM, uses_priv=True, recurrent=False, normalize_inputs=True)
    teacher.update_input_norm(torch.randn(64, OBS_DIM) * 2.0 + 1.0, torch.rand(64, PRIV_DIM))
    return teacher


def test_a_student_that_reproduces_one_shapes_embedding_believes_that_shape():
    teacher = _teacher()
    shapes = np.zeros((3, PRIV_DIM), dtype=np.float32)
    shapes[np.arange(3), np.arange(3)] = 1.0
    shapes[:, 5:] = [[0.6, 0.04, 0.04], [0.3, 0.1, 0.1], [0.8, 0.3, 0.02]]  # extents of three shapes
    envs = 4
    # each robot's p_i holds its own mass and friction (robot 1's differ from robot 0's here)
    mass_friction = np.array([[0.5, 0.7], [0.9, 0.6], [0.2, 1.0], [0.7, 0.8]], dtype=np.float32)
    mass_friction = np.stack([mass_friction, mass_friction[::-1]], axis=1)  # (envs, 2, 2)
    for believed in range(3):
        shape_priv = torch.as_tensor(shapes[believed]).clone()
        shape_priv = shape_priv.expand(envs * 2, -1).clone()
        shape_priv[:, 3:5] = torch.as_tensor(mass_friction.reshape(envs * 2, 2))
        student = copy.deepcopy(teacher)
        student.replace_encoder(TeacherShapeEncoder(teacher, shape_priv[None]))
        tracker = BeliefTracker(student, teacher, shapes, mass_friction_column=3)
        priv = np.zeros((envs, 2, PRIV_DIM), dtype=np.float32)
        priv[:, :, 3:5] = mass_friction
        obs = np.random.default_rng(believed).normal(size=(envs, 2, OBS_DIM)).astype(np.float32)
        tracker.observe(EnvOutput(obs=obs, priv=priv, critic_obs=obs))
        with torch.no_grad():
            student(torch.as_tensor(obs).reshape(1, envs * 2, OBS_DIM), None, student.initial_state(envs * 2),
                    torch.ones(1, envs * 2, dtype=torch.bool))
        tracker.observe(EnvOutput(obs=obs, priv=priv, critic_obs=obs, reward=np.zeros((envs, 2)),
                                  done=np.ones(envs, dtype=bool), truncated=np.ones(envs, dtype=bool)))
        tracker.close()
        assert tracker.episodes.ended == [0, 1, 2, 3]
        assert [row[2] for row in tracker.rows] == [believed] * (envs * 2)  # every robot of every episode
        assert all(row[1] == 0 and row[3] > 1.0 for row in tracker.rows)  # step 0; the nearest strictly nearest


def test_belief_summary_against_hand_counted_rows():
    # (episode, step, believed shape, margin): episode 0 believes shape 0 early and shape 2 late
    rows = [(0, 0, 0, 1.5), (0, 1, 0, 2.5), (0, 2, 2, 3.0), (0, 3, 2, 5.0), (1, 0, 1, 1.0), (1, 3, 2, 4.0)]
    summary = belief_summary(rows, ["bar", "cylinder", "board"], episode_steps=4, early_steps=2, bin_steps=2)
    assert summary["episodes"] == 2
    assert summary["early"] == pytest.approx({"bar": 2 / 3, "cylinder": 1 / 3, "board": 0.0})
    assert summary["late"] == pytest.approx({"bar": 0.0, "cylinder": 0.0, "board": 1.0})
    assert summary["margin_median"] == pytest.approx({"early": 1.5, "late": 4.0})
    assert [b["start"] for b in summary["bins"]] == [0, 2]
    assert summary["bins"][1]["shares"] == summary["late"]


def test_run_folders_without_a_student_are_refused_by_name(tmp_path):
    with pytest.raises(InputError, match="no policy.pt, stage1.pt, experiment.toml"):
        check_belief_runs([str(tmp_path)])
    with pytest.raises(InputError, match="no stage1.pt"):  # a MAPPO run: a policy, no teacher
        check_belief_runs(["checkpoints/table1/mappo_wo_pi_seed0"])


def test_probe_belief_command_writes_shares_of_the_training_shapes(tmp_path, capsys):
    out = tmp_path / "belief"
    code = main(["probe-belief", "scenarios/eval_seen.toml", "--checkpoint", "checkpoints/table1/dereco_seed0",
                 "--trials", "1", "--out", str(out), "--no-progress"])
    assert code == 0 and (out / "belief.png").is_file()
    report = json.loads((out / "belief.json").read_text())
    run = report["runs"]["dereco_seed0"]
    assert list(run["shapes"]) == ["bar", "cylinder", "board"]
    for name in ("bar", "cylinder", "board"):
        entry = run["objects"][name]
        assert entry["episodes"] == 1
        assert sum(entry["early"].values()) == pytest.approx(1.0) and sum(entry["late"].values()) == pytest.approx(1.0)
    assert json.loads(capsys.readouterr().out)["dereco_seed0"]["board"]["late"] == run["objects"]["board"]["late"]
    assert main(["probe-belief", "scenarios/eval_seen.toml", "--checkpoint", "checkpoints/table1/dereco_seed0",
                 "--trials", "0", "--out", str(tmp_path / "refused")]) == 2
    assert not (tmp_path / "refused").exists()  # a refused command writes nothing
