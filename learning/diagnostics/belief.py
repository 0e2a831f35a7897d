r"""Which training object a DeReCo student's encoder takes each object for, step by step.

DeReCo's stage-3 actor acts on g_t, its LSTM encoder's reading of the observation history, where its teacher
acted on g(o_t, p) (:mod:`learning.dereco.stage3`). At the same observation, the teacher's embedding of training
shape k,

.. math:: g_k(t) = g(o_t, p_k), \qquad p_k = [\text{one-hot}(k), m, \mu, \text{extents}(k)]

(the episode's mass m and friction mu, as robot i's privileged information p_i holds them, shape k's catalog
extents), is what the student would have to produce to act as its teacher does on shape k. The student's *belief*
at step t is the nearest of them,

.. math:: k^*(t) = \arg\min_k \lVert g_t - g_k(t) \rVert_2,

and its *margin* the second-nearest distance over the nearest (1: undecided between two shapes). Per object of
the scenario the probe reports the share of robot-steps believing each training shape over the first
``early_steps`` control steps (before contact the observation cannot tell objects apart), over the rest, and per
bin of ``bin_steps`` steps (``belief.png``), and the median margin in each window.

On a seen object the share of the object itself is the encoder's accuracy as the actor uses it. On an unseen object
the shares say whose behaviour the student borrows, above all whose grasp point: the report lists each training
shape's catalog grasp points beside each probed object's grasp points and half-length, so that one can read off
whether borrowing can work (a borrowed grasp point past the object's end never holds it).

Episodes: the first ``episodes`` evaluation episodes of each object (the seeds of
:func:`hybrid_transport.evaluation.episodes.evaluate`, as ``probe-grasp`` plays them), the policy deterministic
with its own recurrent state, as the ``policy`` controller runs it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from hybrid_transport.config.scenario import Scenario
from hybrid_transport.config.schema import InputError
from hybrid_transport.task.env_api import EnvOutput
from learning.diagnostics.episode_numbering import EpisodeNumbering

REPORT_FILE = "belief.json"
PLOT_FILE = "belief.png"
DEFAULT_EPISODES = 16
EARLY_STEPS = 40
BIN_STEPS = 20


class BeliefTracker:
    """Records, per robot and control step, the student's nearest training shape and margin (module doc).

    Hooks the student actor: a forward pre-hook reads the raw observation the actor is given, a forward hook on its
    trunk reads g_t (the first ``out_dim`` trunk inputs); :meth:`observe` (``run_episodes``' callback) keeps the
    step's privileged information and ends episodes; ``ended`` lists the episodes in the order they ended, whose
    first ones are those ``run_episodes`` keeps.
    """

    def __init__(self, student: torch.nn.Module, teacher: torch.nn.Module, shape_priv: np.ndarray,
                 mass_friction_column: int) -> None:
        self.teacher = teacher
        self.shape_priv = torch.as_tensor(shape_priv, dtype=torch.float32)  # (K, P), mass and friction overwritten
        self.column = mass_friction_column
        self.out_dim = student.encoder.out_dim
        self.rows: list[tuple[int, int, int, float]] = []  # (episode, step, k*, margin), both robots
        self.episodes = EpisodeNumbering()
        self._obs: torch.Tensor | None = None
        self._priv: np.ndarray | None = None
        self._pending: dict[int, list[tuple[int, int, int, float]]] = {}
        self._handles = [student.register_forward_pre_hook(self._read_obs),
                         student.trunk.register_forward_hook(self._read_embedding)]

    def close(self) -> None:
        for handle in self._handles:
            handle.remove()

    def _read_obs(self, module: torch.nn.Module, args: tuple) -> None:
        self._obs = args[0].reshape(-1, args[0].shape[-1])

    @torch.no_grad()
    def _read_embedding(self, module: torch.nn.Module, inputs: tuple, output: torch.Tensor) -> None:
        assert self._obs is not None and self._priv is not None, "the actor ran before any observation"
        g = inputs[0].reshape(-1, inputs[0].shape[-1])[:, : self.out_dim]  # (N * 2, out_dim)
        rows = g.shape[0]
        priv = self.shape_priv[:, None, :].repeat(1, rows, 1)  # (K, N * 2, P)
        mass_friction = torch.as_tensor(self._priv[:, :, self.column:self.column + 2].reshape(rows, 2))  # robot i's p_i
        priv[:, :, self.column:self.column + 2] = mass_friction[None]
        g_shapes = self.teacher.encode(self._obs[None].expand(len(priv), -1, -1), priv)  # (K, N * 2, out_dim)
        distance = torch.linalg.vector_norm(g_shapes - g[None], dim=-1)  # (K, N * 2)
        nearest = torch.topk(distance, k=min(2, len(priv)), dim=0, largest=False)
        margin = (nearest.values[1] / nearest.values[0].clamp_min(1e-12) if len(priv) > 1
                  else torch.ones(rows))
        episode, step = self.episodes.current, self.episodes.step
        for row in range(rows):
            env = row // 2
            self._pending[int(episode[env])].append(
                (int(episode[env]), int(step[env]), int(nearest.indices[0, row]), float(margin[row])))

    def observe(self, out: EnvOutput) -> None:
        """``run_episodes``' callback: the reset's output, then every step's."""
        self._priv = out.priv
        if out.done is None:  # the reset: every environment starts an episode
            self._pending = {int(e): [] for e in self.episodes.start(out.obs.shape[0])}
            return
        for _, ended, started in self.episodes.advance(out.done):
            self.rows += self._pending.pop(ended)
            self._pending[started] = []


def shape_privileged_information(teacher_scenario: Scenario) -> np.ndarray:
    """p_k of every training shape k (module doc), mass and friction left at 0 for the tracker to fill."""
    shapes = teacher_scenario.objects.one_hot_shapes
    rows = []
    for index, name in enumerate(shapes):
        one_hot = np.eye(len(shapes))[index]
        rows.append(np.concatenate([one_hot, [0.0, 0.0], teacher_scenario.catalog[name].extents()]))
    return np.asarray(rows, dtype=np.float32)


def belief_summary(rows: Sequence[tuple[int, int, int, float]], shapes: Sequence[str], episode_steps: int,
                   early_steps: int = EARLY_STEPS, bin_steps: int = BIN_STEPS) -> dict[str, Any]:
    """Shares of each believed shape and median margins (module doc) of one object's rows."""
    data = np.asarray(rows, dtype=float).reshape(-1, 4)
    step, believed, margin = data[:, 1], data[:, 2].astype(int), data[:, 3]

    def shares(mask: np.ndarray) -> dict[str, float] | None:
        if not mask.any():
            return None
        counts = np.bincount(believed[mask], minlength=len(shapes))
        return {name: float(c / mask.sum()) for name, c in zip(shapes, counts)}

    def median(mask: np.ndarray) -> float | None:
        return float(np.median(margin[mask])) if mask.any() else None

    early, late = step < early_steps, step >= early_steps
    return {
        "episodes": int(len(np.unique(data[:, 0]))),
        "early": shares(early), "late": shares(late),
        "margin_median": {"early": median(early), "late": median(late)},
        "bins": [{"start": start, "shares": shares((step >= start) & (step < start + bin_steps))}
                 for start in range(0, episode_steps, bin_steps)],
    }


def probe_beliefs(scenario: Scenario, runs: dict[str, Path], episodes: int, progress: bool = True) -> dict[str, Any]:
    """Every DeReCo run of ``runs`` (label -> run folder with ``policy.pt``, ``stage1.pt``, ``experiment.toml``) on
    the first ``episodes`` evaluation episodes of each of ``scenario``'s objects: the report (module doc)."""
    from hybrid_transport.evaluation.episodes import run_episodes
    from hybrid_transport.probes.grasp import object_geometry
    from learning.dereco.methods import actor_from_spec
    from learning.policy_controller import PolicyController
    from learning.runs.checkpoints import load_checkpoint
    from learning.runs.experiment import load_experiment

    names = scenario.objects.names
    report: dict[str, Any] = {"scenario": scenario.name, "episodes_per_object": episodes, "early_steps": EARLY_STEPS,
                              "bin_steps": BIN_STEPS, "objects": {}, "runs": {}}
    for name in names:
        report["objects"][name] = object_geometry(scenario.catalog[name])
    mass_friction_column = len(scenario.objects.one_hot_shapes)
    with tqdm(total=episodes * len(names) * len(runs), desc="belief probe", unit="episode",
              disable=not progress) as bar:
        for label, run in runs.items():
            teacher_state = load_checkpoint(run / "stage1.pt")
            teacher = actor_from_spec(teacher_state["actor_spec"])
            teacher.load_state_dict(teacher_state["actor"])
            teacher.eval()
            teacher_scenario = load_experiment(run / "experiment.toml").load_scenario()
            shapes = list(teacher_scenario.objects.one_hot_shapes)
            shape_priv = shape_privileged_information(teacher_scenario)
            policy_state = load_checkpoint(run / "policy.pt")
            entry: dict[str, Any] = {
                "shapes": {k: {"grasp_abs_x": object_geometry(teacher_scenario.catalog[k])["grasp_abs_x"]}
                           for k in shapes},
                "objects": {}}
            for index, name in enumerate(names):
                controller = PolicyController(policy_state, name=label)
                tracker = BeliefTracker(controller.actor, teacher, shape_priv, mass_friction_column)
                try:
                    run_episodes(scenario, lambda controller=controller: controller, name, episodes,
                                 scenario.evaluation.object_seed(index), progress=bar, observe=tracker.observe)
                finally:
                    tracker.close()
                kept = set(tracker.episodes.ended[:episodes])  # the episodes run_episodes keeps: the first to end
                rows = [row for row in tracker.rows if row[0] in kept]
                entry["objects"][name] = belief_summary(rows, shapes, scenario.episode_steps)
            report["runs"][label] = entry
    return report


def plot_beliefs(report: dict[str, Any], path: str | Path) -> Path:
    """One panel per object and run: the share of robot-steps believing each training shape, per step bin."""
    import matplotlib.pyplot as plt

    from hybrid_transport.evaluation.plots import save_figure  # selects the Agg backend

    objects, labels = list(report["objects"]), list(report["runs"])
    fig, axes = plt.subplots(len(objects), len(labels), figsize=(3.2 * len(labels) + 1, 1.5 * len(objects) + 0.8),
                             squeeze=False, sharex=True, sharey=True)
    for column, label in enumerate(labels):
        run = report["runs"][label]
        shapes = list(run["shapes"])
        for row, name in enumerate(objects):
            ax = axes[row, column]
            bins = [b for b in run["objects"][name]["bins"] if b["shares"] is not None]
            starts = [b["start"] + report["bin_steps"] / 2 for b in bins]
            ax.stackplot(starts, [[b["shares"][k] for b in bins] for k in shapes], labels=shapes, alpha=0.85)
            ax.axvline(report["early_steps"], color="0.3", lw=0.8, ls=":")
            ax.set_ylim(0, 1)
            if column == 0:
                ax.set_ylabel(name, fontsize=8)
            if row == 0:
                ax.set_title(label, fontsize=9)
    axes[-1, 0].set_xlabel("control step")
    axes[0, -1].legend(loc="upper right", fontsize=7, title="believed shape", title_fontsize=7)
    fig.suptitle("which training shape the student's encoder is nearest to (share of robot-steps)", fontsize=9)
    return save_figure(fig, path)


def check_belief_runs(paths: Sequence[str]) -> dict[str, Path]:
    """Run folders by label (a path to a run's ``policy.pt`` names its folder); :class:`InputError` naming the
    folder and what it lacks, or a policy that is not a DeReCo student (its encoder must read the observation
    history alone)."""
    from learning.dereco.methods import actor_from_spec
    from learning.runs.checkpoints import load_checkpoint

    runs: dict[str, Path] = {}
    for text in paths:
        run = Path(text)
        if run.name == "policy.pt" and run.is_file():
            run = run.parent
        missing = [f for f in ("policy.pt", "stage1.pt", "experiment.toml") if not (run / f).is_file()]
        if missing:
            raise InputError(f"option '--checkpoint' = {text!r}: no {', '.join(missing)} in it (a DeReCo run "
                             "folder holds policy.pt, stage1.pt and experiment.toml)")
        actor = actor_from_spec(load_checkpoint(run / "policy.pt")["actor_spec"])
        if not actor.encoder.is_recurrent or actor.encoder.uses_priv:
            raise InputError(f"option '--checkpoint' = {text!r}: its policy.pt is not a DeReCo student (its "
                             "encoder must be recurrent and read no privileged information)")
        if run.name in runs:
            raise InputError(f"option '--checkpoint': two run folders are named {run.name!r}; labels must differ")
        runs[run.name] = run
    return runs

