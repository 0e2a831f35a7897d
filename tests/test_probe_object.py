"""The object probe: the ridge read-out against known answers, and what it finds in privileged and blind actors."""

import json

import numpy as np
import pytest

from learning.diagnostics.object import GROUPS, ProbeData, probe_scores, ridge_fit_predict, ridge_probe

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_ridge_without_penalty_recovers_an_exact_linear_map():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 5)) * [1.0, 2.0, 0.5, 3.0, 1.0] + 4.0
    w = rng.normal(size=(5, 2))
    y = x @ w + [1.0, -2.0]
    (prediction,) = ridge_fit_predict(x, y, x[:10], (0.0,))
    np.testing.assert_allclose(prediction, y[:10], atol=1e-8)
    (shrunk,) = ridge_fit_predict(x, y, x[:10], (1e6,))  # an overwhelming penalty returns the mean
    np.testing.assert_allclose(shrunk, np.broadcast_to(y.mean(axis=0), shrunk.shape), atol=1e-3)


def test_each_target_gets_its_own_cross_validated_penalty():
    rng = np.random.default_rng(1)
    episode = np.repeat(np.arange(40), 25)
    x = rng.normal(size=(len(episode), 30))
    signal = x[:, 0] + 0.1 * rng.normal(size=len(episode))
    noise = rng.normal(size=40)[episode]  # one value per episode, unrelated to the features
    predictions, alphas = ridge_probe(x, np.stack([signal, noise], axis=1), episode, x)
    assert alphas[0] < alphas[1]  # the pure-noise target is shrunk harder
    assert np.corrcoef(predictions[:, 0], signal)[0, 1] > 0.99


def test_probe_scores_per_window_on_synthetic_rows():
    rng = np.random.default_rng(2)
    episodes, steps = 24, 30
    episode = np.repeat(np.arange(episodes), steps)
    step = np.tile(np.arange(steps), episodes)
    identity = np.eye(2)[episode % 4 // 2]  # two objects, both in fit and scored episodes
    mass = rng.uniform(0.2, 1.0, episodes)[episode]
    friction = rng.uniform(0.5, 1.0, episodes)[episode]
    late = (step >= 10)[:, None]
    # the features hold the identity and the mass only from step 10 on, never the friction
    features = np.concatenate([late * identity, late * mass[:, None], rng.normal(size=(len(step), 4))], axis=1)
    data = ProbeData(features=features, targets=np.concatenate([identity, mass[:, None], friction[:, None]], axis=1),
                     step=step, episode=episode)
    report = probe_scores(data, num_objects=2, early_steps=10, bin_steps=10)
    assert report["loss_ratio_to_trivial"]["late"]["identity"] < 0.05
    assert report["loss_ratio_to_trivial"]["late"]["mass"] < 0.05
    assert report["loss_ratio_to_trivial"]["early"]["mass"] > 0.8
    assert report["loss_ratio_to_trivial"]["all"]["friction"] > 0.8
    assert report["by_step"]["step_start"] == [0, 10, 20] and set(GROUPS) <= set(report["by_step"])


def test_a_privileged_actor_holds_the_mass_and_a_blind_one_does_not(tmp_path):
    """Untrained actors: p enters the privileged one's features, nothing of the mass enters the blind one's in a
    one-second episode (no contact)."""
    import subprocess
    import sys

    from conftest import shortened_scenario_text
    from test_policy_controller import policy_checkpoint

    from learning.runs.checkpoints import save_checkpoint

    (tmp_path / "seen.toml").write_text(shortened_scenario_text("eval_seen.toml"))
    scores = {}
    for uses_priv in (True, False):
        checkpoint = policy_checkpoint(uses_priv=uses_priv, recurrent=False)
        path = save_checkpoint(tmp_path / f"priv{uses_priv}" / "policy.pt", checkpoint)
        out = tmp_path / f"probe{uses_priv}"
        done = subprocess.run([sys.executable, "-m", "hybrid_transport.cli", "probe-object",
                               str(tmp_path / "seen.toml"), "--checkpoint", str(path), "--trials", "8",
                               "--out", str(out), "--no-progress"],
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
        report = json.loads((out / "object_probe.json").read_text())
        assert (out / "object_probe.png").is_file() and report["episodes_per_object"] == 8
        scores[uses_priv] = report["loss_ratio_to_trivial"]["all"]
    assert scores[True]["mass"] < 0.3 and scores[True]["identity"] < 0.3
    assert scores[False]["mass"] > 0.8


def test_bad_options_are_refused_before_any_rollout(tmp_path):
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "hybrid_transport.cli", "probe-object", "scenarios/eval_seen.toml",
                           "--checkpoint", str(tmp_path / "none.pt"), "--trials", "1"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "argument --trials: 1 is out of range: allowed [2, " in done.stderr
