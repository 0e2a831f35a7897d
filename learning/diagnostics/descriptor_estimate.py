r"""What a descriptor-mode DeReCo student estimates of the object, step by step, against the truth.

With ``objects.privileged = "descriptor"`` and ``stage2.readout = "privileged"`` the student's encoder reads the
object out explicitly: its LSTM's read-out is an estimate of robot i's descriptor (the 12 physical quantities of
:data:`~hybrid_transport.task.observations.DESCRIPTOR_NAMES`, in robot i's own view), which then goes through the
teacher's frozen encoder layer (:class:`~learning.ppo.networks.PrivilegedLSTMEncoder`). The read-out lives in the
teacher's standardized units; the probe maps it back to metres and kilograms,

.. math:: \hat p_t = \mu + \sigma \odot \hat z_t,

with the teacher's input statistics (mu, sigma) from ``stage1.pt``, and compares it with the episode's true
descriptor p and with the training prior E[p] (what a student that has learned nothing of the episode would say:
:meth:`~hybrid_transport.task.env.TransportEnv.prior_privileged_information` of the training scenario). Per object
and window (the first ``early_steps`` control steps, before the hands touch the object, and the rest):

* the mean absolute error of the estimate and of the prior, per quantity (an estimate that learned something has
  the smaller one late in the episode);
* the *nearest reference* of the late estimates: the share of robot-steps whose geometric part (the first ten
  quantities, standardized) lies nearer to the true object's than to each training shape's (bar, cylinder, board).
  On an object never trained on, a student that snaps to a class is nearest to a training shape; one that
  interpolates is nearest to the truth. This is the descriptor-mode counterpart of ``probe-belief``'s shares.

Per bin of ``bin_steps`` steps the mean estimate of the quantities that decide the grasp (own grasp x, section
width, length) beside their true values (:func:`plot_descriptor_estimates`).

Episodes: the first ``episodes`` evaluation episodes of each object of the scenario (the seeds of
:func:`hybrid_transport.evaluation.episodes.evaluate`), the scenario switched to descriptor privileged information
so that the environment reports the truth (the student reads no p: its episodes are those of the scenario as given).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from hybrid_transport.config.scenario import Scenario
from hybrid_transport.config.schema import InputError
from hybrid_transport.task.env_api import EnvOutput
from hybrid_transport.task.observations import DESCRIPTOR_DIM, DESCRIPTOR_NAMES
from learning.diagnostics.episode_numbering import EpisodeNumbering

REPORT_FILE = "descriptor.json"
EARLY_STEPS = 40
BIN_STEPS = 20
#: the descriptor's geometric part (grasp points, section, length, centre of mass), used for nearest references
GEOMETRY = slice(0, 10)
#: quantities plotted per step bin
PLOTTED = ("grasp_x", "section_width", "length")


class DescriptorTracker:
    """Records, per robot and control step, the student's estimate of its descriptor and the true one.

    A forward hook on the student encoder's history network reads z_t (the read-out, standardized units);
    :meth:`observe` (``run_episodes``' callback) keeps the step's true p and closes episodes. ``ended`` lists
    the episodes in the order they ended: ``run_episodes`` keeps the first of them.
    """

    def __init__(self, student: torch.nn.Module, mean: np.ndarray, scale: np.ndarray) -> None:
        history = getattr(student.encoder, "history", None)
        if history is None or getattr(student.encoder, "priv_dim", 0) != DESCRIPTOR_DIM:
            raise InputError("the policy's encoder does not read out the object descriptor (a DeReCo student "
                             "trained with objects.privileged = 'descriptor' and stage2.readout = 'privileged')")
        self.mean, self.scale = mean, scale
        self.rows: dict[int, list[np.ndarray]] = {}  # episode -> per step (2, 2, P): [estimate, truth] per robot
        self.episodes = EpisodeNumbering()
        self._estimate: np.ndarray | None = None
        self._truth = np.zeros((0, 2, DESCRIPTOR_DIM))  # the true p of the observation the next estimate reads
        self._handle = history.register_forward_hook(self._read_estimate)

    def close(self) -> None:
        self._handle.remove()

    @torch.no_grad()
    def _read_estimate(self, module: torch.nn.Module, inputs: tuple, output: tuple) -> None:
        z = output[0].reshape(-1, 2, DESCRIPTOR_DIM).double().numpy()  # (N, 2, P), environment-major
        self._estimate = self.mean + self.scale * z

    def observe(self, out: EnvOutput) -> None:
        """``run_episodes``' callback: the reset's output, then every step's. The estimate read at a step was
        made from the observation before it, as was the action; it is paired with that observation's truth."""
        if out.done is None:
            self.rows = {int(e): [] for e in self.episodes.start(out.obs.shape[0])}
            self._truth = np.asarray(out.priv, dtype=float)
            return
        if self._estimate is not None:
            for k, episode in enumerate(self.episodes.current):
                self.rows[int(episode)].append(np.stack([self._estimate[k], self._truth[k]]))
        self._truth = np.asarray(out.priv, dtype=float)
        for _, _, started in self.episodes.advance(out.done):
            self.rows[started] = []


def descriptor_summary(episodes: list[np.ndarray], prior: np.ndarray, references: dict[str, np.ndarray],
                       scale: np.ndarray, early_steps: int = EARLY_STEPS, bin_steps: int = BIN_STEPS) -> dict[str, Any]:
    """The report of one object (module doc) from its episodes, each (T, 2, 2, P): step, [estimate, truth], robot.

    ``prior`` (2, P) is E[p] per robot; ``references`` the training shapes' descriptors (2, P) per robot; ``scale``
    the teacher's per-quantity standard deviations (the nearest-reference metric)."""
    steps = np.concatenate([np.arange(len(e)) for e in episodes])
    data = np.concatenate(episodes)  # (S, 2, 2, P)
    estimate, truth = data[:, 0], data[:, 1]  # (S, 2 robots, P)

    def errors(mask: np.ndarray) -> dict[str, Any] | None:
        if not mask.any():
            return None
        est, tru = estimate[mask], truth[mask]
        return {"estimate_abs_error": dict(zip(DESCRIPTOR_NAMES, np.abs(est - tru).mean(axis=(0, 1)).tolist())),
                "prior_abs_error": dict(zip(DESCRIPTOR_NAMES, np.abs(prior[None] - tru).mean(axis=(0, 1)).tolist()))}

    late = steps >= early_steps
    nearest: dict[str, float] | None = None
    if late.any():
        def distance(target: np.ndarray) -> np.ndarray:  # (S_late, 2): standardized geometric distance
            gap = (estimate[late] - target)[..., GEOMETRY] / scale[GEOMETRY]
            return np.linalg.norm(gap, axis=-1)
        labels = ["true object", *references]
        table = np.stack([distance(truth[late]), *(distance(ref[None]) for ref in references.values())])
        winner = table.reshape(len(labels), -1).argmin(axis=0)
        nearest = {label: float(np.mean(winner == i)) for i, label in enumerate(labels)}
    plotted = [DESCRIPTOR_NAMES.index(name) for name in PLOTTED]
    bins = []
    for start in range(0, int(steps.max()) + 1, bin_steps):
        mask = (steps >= start) & (steps < start + bin_steps)
        bins.append({"start": start,
                     "estimate": dict(zip(PLOTTED, estimate[mask][..., plotted].mean(axis=(0, 1)).tolist())),
                     "truth": dict(zip(PLOTTED, truth[mask][..., plotted].mean(axis=(0, 1)).tolist()))})
    return {"episodes": len(episodes), "truth_mean": dict(zip(DESCRIPTOR_NAMES, truth.mean(axis=(0, 1)).tolist())),
            "early": errors(~late), "late": errors(late), "late_nearest_reference": nearest, "bins": bins}


def probe_descriptor_estimates(scenario: Scenario, run: Path, episodes: int, progress: bool = True) -> dict[str, Any]:
    """The DeReCo run in ``run`` (``policy.pt``, ``stage1.pt``, ``experiment.toml``) on the first ``episodes``
    evaluation episodes of each of ``scenario``'s objects: the report (module doc)."""
    from hybrid_transport.evaluation.episodes import run_episodes
    from hybrid_transport.task.env import EpisodeParams, TransportEnv
    from learning.dereco.methods import actor_from_spec
    from learning.policy_controller import PolicyController
    from learning.ppo.input_norm import NORM_EPS
    from learning.runs.checkpoints import load_checkpoint
    from learning.runs.experiment import load_experiment

    teacher_state = load_checkpoint(run / "stage1.pt")
    teacher = actor_from_spec(teacher_state["actor_spec"])
    teacher.load_state_dict(teacher_state["actor"])
    if teacher.priv_norm is None:
        raise InputError(f"{run / 'stage1.pt'}: the teacher kept no input statistics for p (normalize_inputs off); "
                         "the student's read-out cannot be mapped back to physical units")
    mean = teacher.priv_norm.running_mean.double().numpy()
    scale = torch.sqrt(teacher.priv_norm.var + NORM_EPS).double().numpy()  # as RunningNorm standardizes
    training = load_experiment(run / "experiment.toml").load_scenario()
    if training.objects.privileged != "descriptor":
        raise InputError(f"{run}: trained with objects.privileged = {training.objects.privileged!r}; this probe is "
                         "for descriptor-mode students (probe-belief reads one-hot ones)")
    training_env = TransportEnv(training, num_envs=1)
    try:
        prior = training_env.prior_privileged_information().astype(float)
        mass, friction = (float(np.mean(r)) for r in (training.randomization.mass, training.randomization.friction))
        table = float(np.mean(training.randomization.table_height))
        references = {name: training_env.privileged_information(EpisodeParams(name, mass, friction, table))
                      for name in training.objects.names}
    finally:
        training_env.close()
    probed = dataclasses.replace(scenario, objects=dataclasses.replace(scenario.objects, privileged="descriptor"))
    policy_state = load_checkpoint(run / "policy.pt")
    report: dict[str, Any] = {"scenario": scenario.name, "run": str(run), "episodes_per_object": episodes,
                              "early_steps": EARLY_STEPS, "bin_steps": BIN_STEPS, "descriptor_names": DESCRIPTOR_NAMES,
                              "prior": dict(zip(DESCRIPTOR_NAMES, prior[0].tolist())),  # robot 0's view
                              "references": {k: dict(zip(DESCRIPTOR_NAMES, v[0].tolist()))
                                             for k, v in references.items()},
                              "objects": {}}
    with tqdm(total=episodes * len(scenario.objects.names), desc="descriptor probe", unit="episode",
              disable=not progress) as bar:
        for index, name in enumerate(scenario.objects.names):
            controller = PolicyController(policy_state, name="student")
            tracker = DescriptorTracker(controller.actor, mean, scale)
            try:
                run_episodes(probed, lambda controller=controller: controller, name, episodes,
                             scenario.evaluation.object_seed(index), progress=bar, observe=tracker.observe)
            finally:
                tracker.close()
            kept = [np.asarray(tracker.rows[e]) for e in tracker.episodes.ended[:episodes] if tracker.rows[e]]
            references_here = {k: v for k, v in references.items() if k != name}
            report["objects"][name] = descriptor_summary(kept, prior, references_here, scale)
    return report


def plot_descriptor_estimates(report: dict[str, Any], path: str | Path) -> Path:
    """One row per object, one column per plotted quantity: the mean estimate per step bin (solid) beside the
    truth (dashed) and the training prior (dotted)."""
    import matplotlib.pyplot as plt

    from hybrid_transport.evaluation.plots import save_figure  # selects the Agg backend

    names = list(report["objects"])
    fig, axes = plt.subplots(len(names), len(PLOTTED), figsize=(3.2 * len(PLOTTED), 1.9 * len(names)),
                             squeeze=False, sharex=True)
    for row, name in enumerate(names):
        bins = report["objects"][name]["bins"]
        starts = [b["start"] for b in bins]
        for col, quantity in enumerate(PLOTTED):
            ax = axes[row, col]
            ax.plot(starts, [b["estimate"][quantity] for b in bins], color="tab:blue", label="estimate")
            ax.plot(starts, [b["truth"][quantity] for b in bins], color="black", linestyle="--", label="truth")
            ax.axhline(report["prior"][quantity], color="tab:gray", linestyle=":", label="training prior")
            if row == 0:
                ax.set_title(f"{quantity} (m)")
            if col == 0:
                ax.set_ylabel(name)
    axes[0, -1].legend(fontsize=7, loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("control step")
    fig.suptitle(f"student's descriptor estimate on {report['scenario']}")
    return save_figure(fig, path)
