r"""How much of the object a trained actor's features hold (a linear probe, any method).

DeReCo's claim is that its actor infers the object from its local observation history. Its encoder's stage-2 error
(``stage2_report.json``) measures that for DeReCo alone; this probe asks the same question of any trained actor,
so that methods can be compared: the DeReCo student, the LSTM baselines (whose memory may hold the object
without being asked to), the feed-forward baselines (which see one observation) and the privileged actors (which
read p, a sanity check: their features must hold it).

Features. At every control step the actor's decision layers see ``z_t = [g_t, f_t]``, the encoder's output and the
observation layer's (the trunk's input, :class:`learning.ppo.networks.Actor`); the probe records ``z_t`` of each
robot while the policy runs as the ``policy`` controller does (deterministic, its own recurrent state).

Targets. ``q = [identity one-hot over the scenario's objects, mass, friction]`` of the episode's object, per robot
(mass and friction as the robot's own privileged information p_i holds them).

Read-out. A ridge regression ``q_hat = W^T (z - mu_z) / sigma_z + mu_q``, ``W = (Z^T Z + alpha n I)^{-1} Z^T
(Q - mu_q)`` on the standardised features ``Z`` of the training episodes (even episode numbers; n rows), scored on
the others. A linear probe: what it reads, the actor's next layer can read too. Mass and friction are constant
over an episode, so the fit sees only as many distinct values as it has episodes; each target component's
``alpha`` is therefore chosen from :data:`ALPHAS` by cross-validation over the training episodes (:data:`FOLDS`
folds of whole episodes), never on the scored episodes. The largest alpha all but returns the trivial predictor.

Score. Per target component, the held-out mean squared error of the probe over that of the trivial predictor
(the training mean ``mu_q``): 0 is perfect, 1 is no information (above 1 is over-fitting). Reported per group
(``identity``: the mean over its one-hot components; ``mass``; ``friction``), over all steps, the first
``early_steps`` control steps (before contact the observation cannot tell objects apart), the rest, and per bin
of ``bin_steps`` steps (``object_probe.png``). A scenario with one object has no ``identity`` score. A low late
score says the features hold the object, not how they came to: the episode's course tells objects apart too (an
object never lifted lies elsewhere than one carried); the early window is the test of inference before contact.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from hybrid_transport.config.scenario import Scenario
from hybrid_transport.evaluation.episodes import controller_commands, object_scenario
from hybrid_transport.task.env import TransportEnv
from learning.diagnostics.episode_numbering import EpisodeNumbering

PROBE_FILE = "object_probe.json"
PLOT_FILE = "object_probe.png"
GROUPS = ("identity", "mass", "friction")
#: ridge strengths the cross-validation chooses from (relative to the number of rows)
ALPHAS = (1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1000.0)
FOLDS = 4
DEFAULT_EPISODES = 32
DEFAULT_SEED = 20261215


@dataclass(frozen=True)
class ProbeData:
    """Rows of (robot, control step) from complete episodes."""

    features: np.ndarray  #: (R, F) the trunk's input z_t
    targets: np.ndarray  #: (R, K + 2) identity one-hot over the K objects, mass, friction
    step: np.ndarray  #: (R,) control step within the episode, from 0
    episode: np.ndarray  #: (R,) episode number, unique over the objects


def collect_probe_data(scenario: Scenario, controller, episodes_per_object: int, seed: int,
                       progress: bool = True) -> ProbeData:
    """Run ``controller`` (a :class:`learning.policy_controller.PolicyController`) for ``episodes_per_object``
    complete episodes of each of ``scenario``'s objects and record the trunk input of its actor per robot."""
    names = list(scenario.objects.names)
    captured: list[torch.Tensor] = []
    hook = controller.actor.trunk.register_forward_hook(lambda module, inputs, output: captured.append(inputs[0]))
    rows: dict[str, list[np.ndarray]] = {"features": [], "targets": [], "step": [], "episode": []}
    bar = tqdm(total=episodes_per_object * len(names), desc="probe rollouts", unit="episode", disable=not progress)
    numbering = EpisodeNumbering()
    try:
        for j, name in enumerate(names):
            num_envs = max(1, min(scenario.sim.num_envs, episodes_per_object))
            env = TransportEnv(object_scenario(scenario, name, num_envs))
            shapes = len(env.one_hot_shapes)
            try:
                out = env.reset(seed=seed + 1000 * j)
                controller.reset(num_envs)
                pending: dict[int, list[tuple]] = {int(e): [] for e in numbering.start(num_envs)}
                completed = 0
                while completed < episodes_per_object:
                    captured.clear()
                    actions = controller_commands(controller, out)
                    z = captured[-1][0].reshape(num_envs, 2, -1).numpy()
                    target = np.zeros((num_envs, 2, len(names) + 2), dtype=np.float32)
                    target[:, :, j] = 1.0
                    target[:, :, len(names):] = out.priv[:, :, shapes:shapes + 2]
                    for k in range(num_envs):
                        pending[int(numbering.current[k])].append((z[k], target[k], int(numbering.step[k])))
                    out = env.step(actions)
                    for _, ended, started in numbering.advance(out.done):
                        if completed < episodes_per_object:
                            _keep(rows, pending.pop(ended), ended)
                            completed += 1
                            bar.update(1)
                        else:
                            pending.pop(ended)
                        pending[started] = []
                    if out.done.any():
                        controller.reset(num_envs, out.done)
            finally:
                env.close()
    finally:
        hook.remove()
        bar.close()
    return ProbeData(features=np.concatenate(rows["features"]), targets=np.concatenate(rows["targets"]),
                     step=np.concatenate(rows["step"]), episode=np.concatenate(rows["episode"]))


def _keep(rows: dict[str, list[np.ndarray]], records: list[tuple], episode: int) -> None:
    """Both robots' rows of one complete episode."""
    z = np.stack([r[0] for r in records])  # (T, 2, F)
    t = np.stack([r[1] for r in records])  # (T, 2, K + 2)
    steps = np.array([r[2] for r in records])
    rows["features"].append(z.reshape(-1, z.shape[-1]))
    rows["targets"].append(t.reshape(-1, t.shape[-1]))
    rows["step"].append(np.repeat(steps, 2))
    rows["episode"].append(np.full(len(steps) * 2, episode))


def ridge_fit_predict(train_x: np.ndarray, train_y: np.ndarray, test_x: np.ndarray,
                      alphas: tuple[float, ...]) -> list[np.ndarray]:
    """The ridge read-out of the module doc fitted on (train_x, train_y) once per ``alpha``; its predictions for
    test_x, one array per alpha (one eigendecomposition of the Gram matrix serves them all)."""
    if min(alphas) < 0:
        raise ValueError(f"alphas must be >= 0, got {alphas}")
    mu, sigma = train_x.mean(axis=0), train_x.std(axis=0)
    sigma = np.where(sigma > 1e-8, sigma, 1.0)  # a constant feature (a dead ReLU) stays zero after centring
    x = (train_x - mu) / sigma
    y_mean = train_y.mean(axis=0)
    eigenvalues, basis = np.linalg.eigh(x.T @ x)
    projected = basis.T @ (x.T @ (train_y - y_mean))
    test = ((test_x - mu) / sigma) @ basis
    return [test @ (projected / (eigenvalues + alpha * len(x))[:, None]) + y_mean for alpha in alphas]


def select_alphas(features: np.ndarray, targets: np.ndarray, episode: np.ndarray,
                  alphas: tuple[float, ...] = ALPHAS, folds: int = FOLDS) -> np.ndarray:
    """Per target column, the alpha of ``alphas`` with the least cross-validated squared error over folds of
    whole episodes (module doc)."""
    fold = np.unique(episode, return_inverse=True)[1] % folds
    errors = np.zeros((len(alphas), targets.shape[1]))
    for k in range(folds):
        held = fold == k
        if not held.any() or held.all():
            continue
        for a, prediction in enumerate(ridge_fit_predict(features[~held], targets[~held], features[held], alphas)):
            errors[a] += ((prediction - targets[held]) ** 2).sum(axis=0)
    return np.asarray(alphas)[np.argmin(errors, axis=0)]


def ridge_probe(train_x: np.ndarray, train_y: np.ndarray, train_episode: np.ndarray,
                test_x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Predictions for ``test_x``, each column with its cross-validated alpha, and those alphas."""
    chosen = select_alphas(train_x, train_y, train_episode)
    unique = tuple(float(a) for a in np.unique(chosen))
    predictions = dict(zip(unique, ridge_fit_predict(train_x, train_y, test_x, unique)))
    columns = [predictions[float(a)][:, c] for c, a in enumerate(chosen)]
    return np.stack(columns, axis=1), chosen


def _group_ratios(error: np.ndarray, trivial: np.ndarray, num_objects: int) -> dict[str, float | None]:
    """Probe MSE over trivial MSE per group; None where the trivial error is zero (nothing to predict)."""
    ratio = np.where(trivial > 1e-12, error / np.maximum(trivial, 1e-12), np.nan)
    groups = {"identity": ratio[:num_objects] if num_objects > 1 else np.array([np.nan]),
              "mass": ratio[num_objects:num_objects + 1], "friction": ratio[num_objects + 1:num_objects + 2]}
    out = {}
    for name, values in groups.items():
        values = values[np.isfinite(values)]
        out[name] = float(values.mean()) if len(values) else None
    return out


def probe_scores(data: ProbeData, num_objects: int, *, early_steps: int = 40, bin_steps: int = 20) -> dict[str, Any]:
    """Fit on the even episodes (alpha cross-validated among them), score on the odd ones (module doc)."""
    train = data.episode % 2 == 0
    test = ~train
    if len(np.unique(data.episode[train])) < 2 or not test.any():
        raise ValueError("the probe needs at least three episodes (two to fit and cross-validate, one to score)")
    prediction, alphas = ridge_probe(data.features[train], data.targets[train], data.episode[train] // 2,
                                     data.features[test])
    baseline = data.targets[train].mean(axis=0)
    truth, steps = data.targets[test], data.step[test]

    def ratios(mask: np.ndarray) -> dict[str, float | None]:
        if not mask.any():
            return {name: None for name in GROUPS}
        error = ((prediction[mask] - truth[mask]) ** 2).mean(axis=0)
        trivial = ((baseline - truth[mask]) ** 2).mean(axis=0)
        return _group_ratios(error, trivial, num_objects)

    starts = list(range(0, int(steps.max()) + 1, bin_steps))
    by_step = {"step_start": starts} | {name: [] for name in GROUPS}
    for start in starts:
        scores = ratios((steps >= start) & (steps < start + bin_steps))
        for name in GROUPS:
            by_step[name].append(scores[name])
    return {
        "loss_ratio_to_trivial": {"all": ratios(np.ones_like(steps, dtype=bool)), "early": ratios(steps < early_steps),
                                  "late": ratios(steps >= early_steps)},
        "early_steps": early_steps, "bin_steps": bin_steps, "alpha_per_target": alphas.tolist(),
        "rows": {"fit": int(train.sum()), "scored": int(test.sum())}, "features": int(data.features.shape[1]),
        "by_step": by_step,
    }


def plot_probe(report: dict[str, Any], path: str | Path) -> Path:
    """The probe's score per bin of control steps, one line per target group."""
    import matplotlib.pyplot as plt

    from hybrid_transport.evaluation.plots import save_figure  # selects the Agg backend

    by_step = report["by_step"]
    centres = np.array(by_step["step_start"]) + report["bin_steps"] / 2
    figure, axis = plt.subplots(figsize=(6.4, 3.6))
    for name in GROUPS:
        values = np.array([math.nan if v is None else v for v in by_step[name]], dtype=float)
        if np.isfinite(values).any():
            axis.plot(centres, values, marker="o", markersize=3, label=name)
    axis.axhline(1.0, color="grey", linestyle="--", linewidth=1, label="no information (trivial predictor)")
    axis.axvline(report["early_steps"], color="grey", linestyle=":", linewidth=1)
    axis.set_xlabel("control step of the episode")
    axis.set_ylabel("probe MSE / trivial MSE")
    axis.set_ylim(bottom=0.0)
    axis.set_title(f"{report['policy_label']} on {report['scenario']}: what its features hold of the object",
                   fontsize=9)
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8)
    return save_figure(figure, path, dpi=120)


def probe_policy(policy_path: str | Path, scenario: Scenario, out: str | Path, *, episodes: int = DEFAULT_EPISODES,
                 seed: int = DEFAULT_SEED, early_steps: int = 40, progress: bool = True) -> dict[str, Any]:
    """Probe the policy at ``policy_path`` on ``scenario``; write ``object_probe.json`` and ``object_probe.png``
    into ``out``; return the report."""
    from learning.policy_controller import PolicyController

    controller = PolicyController.from_checkpoint(checkpoint=policy_path, scenario=scenario)
    with torch.no_grad():
        data = collect_probe_data(scenario, controller, episodes, seed, progress=progress)
    report = {"policy": str(policy_path), "policy_label": controller.name, "method": controller.method,
              "stage": controller.stage, "scenario": scenario.name, "objects": list(scenario.objects.names),
              "episodes_per_object": episodes, "seed": seed}
    report |= probe_scores(data, len(scenario.objects.names), early_steps=early_steps)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / PROBE_FILE).write_text(json.dumps(report, indent=1))
    plot_probe(report, out / PLOT_FILE)
    return report

