"""The descriptor-estimate probe's summary on constructed episodes: known errors and nearest references."""

import numpy as np
import pytest

from hybrid_transport.task.observations import DESCRIPTOR_DIM, DESCRIPTOR_NAMES
from learning.diagnostics.descriptor_estimate import descriptor_summary


def _episode(estimate: np.ndarray, truth: np.ndarray, steps: int) -> np.ndarray:
    """(steps, 2, 2, P): the same estimate and truth for both robots at every step."""
    row = np.stack([np.stack([estimate, estimate]), np.stack([truth, truth])])
    return np.repeat(row[None], steps, axis=0)


def test_summary_errors_and_nearest_reference_have_known_values():
    truth = np.linspace(0.1, 1.2, DESCRIPTOR_DIM)
    bar = truth.copy()
    bar[7] += 0.3  # the bar is 0.3 m longer than the probed object
    prior = np.repeat((truth + 0.05)[None], 2, axis=0)
    scale = np.ones(DESCRIPTOR_DIM)
    early_guess = bar  # before contact the student says "bar"
    late_guess = truth + 0.01  # after contact it is 1 cm off on every quantity: nearer the truth than the bar
    episodes = [np.concatenate([_episode(early_guess, truth, 40), _episode(late_guess, truth, 60)])]
    summary = descriptor_summary(episodes, prior, {"bar": np.stack([bar, bar])}, scale, early_steps=40, bin_steps=20)

    late = summary["late"]["estimate_abs_error"]
    assert all(late[name] == pytest.approx(0.01) for name in DESCRIPTOR_NAMES)
    assert summary["late"]["prior_abs_error"]["length"] == pytest.approx(0.05)
    early = summary["early"]["estimate_abs_error"]
    assert early["length"] == pytest.approx(0.3) and early["mass"] == pytest.approx(0.0)
    assert summary["late_nearest_reference"] == {"true object": 1.0, "bar": 0.0}
    assert [b["start"] for b in summary["bins"]] == [0, 20, 40, 60, 80]
    assert summary["bins"][0]["estimate"]["length"] == pytest.approx(bar[7])
    assert summary["bins"][-1]["truth"]["length"] == pytest.approx(truth[7])


def test_a_student_that_snaps_to_a_training_shape_is_nearest_to_it():
    truth = np.full(DESCRIPTOR_DIM, 0.2)
    cylinder = truth.copy()
    cylinder[:10] += 0.02  # a training shape near, but not at, the probed object
    snapped = cylinder.copy()
    episodes = [_episode(snapped, truth, 80), _episode(snapped, truth, 50)]
    summary = descriptor_summary(episodes, np.stack([truth, truth]), {"cylinder": np.stack([cylinder, cylinder])},
                                 np.full(DESCRIPTOR_DIM, 0.1))
    assert summary["episodes"] == 2
    assert summary["late_nearest_reference"] == {"true object": 0.0, "cylinder": 1.0}
    # scale only changes the distances, not which reference is nearest; errors stay in physical units
    assert summary["late"]["estimate_abs_error"]["grasp_x"] == pytest.approx(0.02)


def _run_folder(root, name: str, scenario: str):
    run = root / name
    run.mkdir()
    (run / "experiment.toml").write_text(f'name = "{name}"\ndescription = "a test run"\nscenario = "{scenario}"\n'
                                         'methods = ["dereco"]\nseeds = [0]\n')
    return run


def test_probe_belief_takes_the_mode_from_the_runs_and_refuses_a_mix(tmp_path):
    from hybrid_transport.config.schema import InputError
    from learning.cli.probe_belief import descriptor_mode

    one_hot = _run_folder(tmp_path, "paper", "train.toml")
    descriptor = _run_folder(tmp_path, "procedural", "train_procedural.toml")
    assert descriptor_mode({"procedural": descriptor}) is True
    assert descriptor_mode({"paper": one_hot}) is False
    with pytest.raises(InputError, match="paper \\(one_hot\\), procedural \\(descriptor\\)"):
        descriptor_mode({"paper": one_hot, "procedural": descriptor})
