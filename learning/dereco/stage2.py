"""DeReCo stage 2: collect (o_t, g_t) with the stage-1 policy and fit the adaptive encoder (paper, Method).

*Data collection*: the stage-1 policy is rolled out on objects the scenario samples (shape from the training
set, mass, friction and table height uniform) for ``stage2.episodes`` episodes, recording for each robot i and
step t its observation o_t^i and privileged information p_t^i (its own row of the environment's ``priv``) as the
actor's layers see them (normalized, when the actor normalizes its inputs), and the stage-1 representation
g_t^i = ReLU(W_e [o_t^i, p_t^i] + b_e). Actions are *sampled* from the stage-1 Gaussian, as in training: stage 3
runs the stochastic policy, so the encoder must know the states that exploration visits.

*Supervised learning*: an encoder e_psi reads each robot's observation history from the start of its episode
and is trained on

    L(psi) = (1 / sum_s |T_s|) sum_s sum_{t in T_s} (1/128) || e_psi(o_1..o_t) - g_t ||^2

over the training episodes s (full-episode back-propagation through time, Adam, gradient norm clipped to 1).
``stage2.readout`` chooses e_psi: "embedding" (the paper's: a one-layer LSTM of 128 units with a linear
read-out to g, :class:`~learning.ppo.networks.LSTMEncoder`) or "privileged" (the read-out estimates p, which goes
through the frozen stage-1 encoder layer, :class:`~learning.ppo.networks.PrivilegedLSTMEncoder`). A held-out set
of whole episodes (``validation_fraction``; both robots of an episode stay on the same side of the split)
gives the validation loss after every epoch; the epoch with the lowest validation loss is kept.

*Relabelled rollouts of the student* (``stage2.dagger_rounds`` = R > 0, DAgger-style): the states the
teacher visits are not those the stage-3 actor will visit once it acts on the encoder's estimate. After the
first fit, each round rolls out the student (the stage-1 actor with the current encoder, as stage 3 starts it;
sampled actions) for ``stage2.episodes`` more episodes, labels every step with the teacher's g_t (computed from
the true p), adds them to the data and fits a new encoder on the union (a fresh split by whole episodes).

*What the encoder is judged against*: the **trivial predictor** g_triv(o_t) = ReLU(W_e [o_t, p_mean] + b_e),
the stage-1 encoder given the mean privileged information of the training episodes: it knows the observation
exactly and nothing about the object, so an encoder that recovers no object information scores about as well.
Its validation loss is reported beside the encoder's, over all steps and over the first ``early_steps`` steps
of each episode separately (where grasps are decided and the history is short); so is the loss of predicting
the mean target (the variance of g, a weaker baseline).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from learning.ppo.env_protocol import MultiAgentVecEnv
from learning.ppo.input_norm import NORM_EPS
from learning.ppo.networks import HIDDEN_SIZE, Actor, Encoder, FeedForwardEncoder, LSTMEncoder, PrivilegedLSTMEncoder
from learning.runs.experiment import Stage2Section
from learning.runs.training_log import TrainingLog

ENCODER_MAX_GRAD_NORM = 1.0
STAGE2_LOG_COLUMNS = ("epoch", "train_loss", "validation_loss")


@dataclass(frozen=True)
class EncoderDataset:
    """Robot sequences of one episode each, time-major and zero-padded to the longest episode.

    ``obs`` (L, S, obs_dim) and ``priv`` (L, S, priv_dim) as the stage-1 layers see them, ``targets``
    (L, S, g_dim) the stage-1 representations, ``mask`` (L, S) True on the steps that exist, ``episode`` (S,)
    the episode each sequence belongs to (2 sequences per episode).
    """

    obs: torch.Tensor
    priv: torch.Tensor
    targets: torch.Tensor
    mask: torch.Tensor
    episode: torch.Tensor

    @property
    def num_sequences(self) -> int:
        return self.obs.shape[1]

    @property
    def num_steps(self) -> int:
        return int(self.mask.sum())

    def select(self, sequences: torch.Tensor) -> EncoderDataset:
        return EncoderDataset(self.obs[:, sequences], self.priv[:, sequences], self.targets[:, sequences],
                              self.mask[:, sequences], self.episode[sequences])

    def concatenate(self, other: EncoderDataset) -> EncoderDataset:
        """The sequences of both (``other``'s episodes renumbered after this one's), padded to the longer."""
        length = max(self.obs.shape[0], other.obs.shape[0])

        def padded(tensor: torch.Tensor) -> torch.Tensor:
            pad = torch.zeros(length - tensor.shape[0], *tensor.shape[1:], dtype=tensor.dtype)
            return torch.cat([tensor, pad])

        parts = [torch.cat([padded(getattr(self, name)), padded(getattr(other, name))], dim=1)
                 for name in ("obs", "priv", "targets", "mask")]
        episode = torch.cat([self.episode, other.episode + int(self.episode.max()) + 1])
        return EncoderDataset(*parts, episode)

    def first_steps(self, steps: int) -> EncoderDataset:
        """The same sequences with the mask limited to their first ``steps`` steps."""
        mask = self.mask.clone()
        mask[steps:] = False
        return EncoderDataset(self.obs, self.priv, self.targets, mask, self.episode)

    def split(self, validation_fraction: float, generator: torch.Generator) -> tuple[EncoderDataset, EncoderDataset]:
        """(training, validation) by whole episodes; at least one episode on each side."""
        episodes = torch.unique(self.episode)
        if len(episodes) < 2:
            raise ValueError("the stage-2 dataset needs at least 2 episodes to hold one out for validation")
        held_out = min(len(episodes) - 1, max(1, round(validation_fraction * len(episodes))))
        shuffled = episodes[torch.randperm(len(episodes), generator=generator)]
        validation = torch.isin(self.episode, shuffled[:held_out])
        return self.select((~validation).nonzero().flatten()), self.select(validation.nonzero().flatten())


def _check_teacher(teacher: Actor) -> FeedForwardEncoder:
    if not isinstance(teacher.encoder, FeedForwardEncoder) or not teacher.encoder.uses_priv:
        raise ValueError("the stage-2 teacher must be a stage-1 actor with a feed-forward encoder of (o, p)")
    return teacher.encoder


@torch.no_grad()
def collect_encoder_dataset(env: MultiAgentVecEnv, teacher: Actor, episodes: int, seed: int,
                            behaviour: Actor | None = None) -> EncoderDataset:
    """Roll out ``behaviour`` (default: the stage-1 ``teacher``; sampled actions) until ``episodes`` episodes
    ended; record the layer inputs and the teacher's representations (module doc)."""
    teacher_encoder = _check_teacher(teacher)
    actor = behaviour if behaviour is not None else teacher
    n, a = env.num_envs, env.num_agents
    generator = torch.Generator().manual_seed(seed)
    output = env.reset(seed=seed)
    state, starts = actor.initial_state(n * a), torch.ones(1, n * a, dtype=torch.bool)
    step_obs: list[np.ndarray] = []
    step_priv: list[np.ndarray] = []
    step_targets: list[np.ndarray] = []
    episode_start = np.zeros(n, dtype=np.int64)
    finished: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    while len(finished) < episodes:
        obs = torch.as_tensor(output.obs, dtype=torch.float32).reshape(n * a, -1)
        priv = torch.as_tensor(output.priv, dtype=torch.float32).reshape(n * a, -1)
        layer_obs, layer_priv = teacher.normalize(obs, priv)
        step_obs.append(layer_obs.reshape(n, a, -1).numpy())
        step_priv.append(layer_priv.reshape(n, a, -1).numpy())
        step_targets.append(teacher_encoder.encode(layer_obs, layer_priv).reshape(n, a, -1).numpy())
        mean, state = actor(obs[None], priv[None], state, starts)
        actions = mean[0] + torch.exp(actor.log_std) * torch.randn(mean.shape[1:], generator=generator)
        output = env.step(actions.clamp(-1.0, 1.0).reshape(n, a, -1).numpy())
        assert output.done is not None
        starts = torch.as_tensor(output.done).repeat_interleave(a)[None]
        t = len(step_obs)
        for k in np.flatnonzero(output.done):
            window = slice(episode_start[k], t)
            finished.append(tuple(np.stack([s[k] for s in steps[window]])  # (L, A, dim) each
                                  for steps in (step_obs, step_priv, step_targets)))
            episode_start[k] = t
    finished = finished[:episodes]
    length = max(obs.shape[0] for obs, _, _ in finished)
    sequences = len(finished) * a
    tensors = [torch.zeros(length, sequences, part.shape[-1]) for part in finished[0]]
    mask = torch.zeros(length, sequences, dtype=torch.bool)
    for e, parts in enumerate(finished):
        steps = parts[0].shape[0]
        for tensor, part in zip(tensors, parts):
            tensor[:steps, e * a : (e + 1) * a] = torch.from_numpy(part)
        mask[:steps, e * a : (e + 1) * a] = True
    episode = torch.arange(len(finished)).repeat_interleave(a)
    return EncoderDataset(tensors[0], tensors[1], tensors[2], mask, episode)


def _masked_mse(predicted: torch.Tensor, data: EncoderDataset) -> torch.Tensor:
    error = (predicted - data.targets).square().mean(dim=-1)
    return (error * data.mask).sum() / data.mask.sum()


def encoder_loss(encoder: Encoder, data: EncoderDataset) -> torch.Tensor:
    """Masked MSE between e_psi(o_1..o_t) and g_t, averaged over the existing steps and the g features."""
    length, batch = data.mask.shape
    starts = torch.zeros(length, batch, dtype=torch.bool)
    starts[0] = True
    predicted, _ = encoder(data.obs, None, encoder.initial_state(batch), starts)
    return _masked_mse(predicted, data)


@torch.no_grad()
def trivial_loss(teacher_encoder: FeedForwardEncoder, train: EncoderDataset, validation: EncoderDataset) -> float:
    """Validation MSE of the trivial predictor ReLU(W_e [o_t, p_mean] + b_e), p_mean over the training steps."""
    priv_mean = train.priv[train.mask].mean(dim=0)
    predicted = teacher_encoder.encode(validation.obs, priv_mean.expand_as(validation.priv))
    return float(_masked_mse(predicted, validation))


def mean_target_loss(train: EncoderDataset, validation: EncoderDataset) -> float:
    """Validation MSE of the constant prediction mean(g) over the training steps (the variance of g)."""
    mean = train.targets[train.mask].mean(dim=0)
    error = (validation.targets - mean).square().mean(dim=-1)
    return float((error * validation.mask).sum() / validation.mask.sum())


def new_encoder(readout: str, teacher_encoder: FeedForwardEncoder, obs_dim: int) -> Encoder:
    """The untrained encoder of ``stage2.readout`` (module doc)."""
    if readout == "privileged":
        return PrivilegedLSTMEncoder.from_teacher(teacher_encoder, HIDDEN_SIZE)
    if readout == "embedding":
        return LSTMEncoder(obs_dim, HIDDEN_SIZE, teacher_encoder.out_dim)
    raise ValueError(f"unknown stage-2 readout {readout!r}")


def train_adaptive_encoder(
    dataset: EncoderDataset,
    teacher_encoder: FeedForwardEncoder,
    settings: Stage2Section,
    *,
    seed: int,
    log: TrainingLog | None = None,
    on_epoch: Callable[[dict[str, float]], None] | None = None,
    progress: bool = False,
) -> tuple[Encoder, dict[str, float]]:
    """Fit the encoder of ``settings.readout`` to the dataset (module doc); return the best-validation encoder
    and its report: ``validation_loss`` (best), ``best_epoch``, ``initial_validation_loss``, ``trivial_loss``,
    ``mean_target_loss``, and the ``early_*`` losses over the first ``early_steps`` steps."""
    generator = torch.Generator().manual_seed(seed)
    train, validation = dataset.split(settings.validation_fraction, generator)
    torch.manual_seed(seed)
    encoder = new_encoder(settings.readout, teacher_encoder, dataset.obs.shape[-1])
    trainable = [p for p in encoder.parameters() if p.requires_grad]
    optimizer = torch.optim.Adam(trainable, lr=settings.lr)
    with torch.no_grad():
        initial = float(encoder_loss(encoder, validation))
    best_loss, best_epoch, best_state = initial, 0, copy.deepcopy(encoder.state_dict())
    for epoch in tqdm(range(1, settings.epochs + 1), desc="stage2 encoder", unit="epoch", disable=not progress):
        order = torch.randperm(train.num_sequences, generator=generator)
        weighted_loss, steps = 0.0, 0
        for begin in range(0, train.num_sequences, settings.batch_size):
            batch = train.select(order[begin : begin + settings.batch_size])
            loss = encoder_loss(encoder, batch)
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(trainable, ENCODER_MAX_GRAD_NORM)
            optimizer.step()
            weighted_loss += loss.item() * batch.num_steps
            steps += batch.num_steps
        with torch.no_grad():
            validation_loss = float(encoder_loss(encoder, validation))
        if validation_loss < best_loss:
            best_loss, best_epoch, best_state = validation_loss, epoch, copy.deepcopy(encoder.state_dict())
        row = {"epoch": epoch, "train_loss": weighted_loss / steps, "validation_loss": validation_loss}
        if log is not None:
            log.append(row)
        if on_epoch is not None:
            on_epoch(row)
    encoder.load_state_dict(best_state)
    early_validation = validation.first_steps(settings.early_steps)
    with torch.no_grad():
        early_loss = float(encoder_loss(encoder, early_validation))
    report = {
        "validation_loss": best_loss,
        "best_epoch": float(best_epoch),
        "initial_validation_loss": initial,
        "trivial_loss": trivial_loss(teacher_encoder, train, validation),
        "mean_target_loss": mean_target_loss(train, validation),
        "early_steps": float(settings.early_steps),
        "early_validation_loss": early_loss,
        "early_trivial_loss": trivial_loss(teacher_encoder, train, early_validation),
        "validation_episodes": float(len(torch.unique(validation.episode))),
    }
    report["loss_ratio_to_trivial"] = report["validation_loss"] / report["trivial_loss"]
    report["early_loss_ratio_to_trivial"] = report["early_validation_loss"] / report["early_trivial_loss"]
    return encoder, report


@torch.no_grad()
def student_rollout_losses(env: MultiAgentVecEnv, teacher: Actor, student: Actor, encoder: Encoder,
                           priv_mean: torch.Tensor, *, episodes: int, seed: int, early_steps: int) -> dict[str, float]:
    """The encoder judged on the states it will meet: fresh rollouts of ``student`` (the stage-1 actor with
    ``encoder``; sampled actions), every step labelled with the teacher's g_t from the true p.

    The fitted encoder's validation loss is measured on the data it was fitted to, whose actions a_{t-1} (part
    of o_t) and visited states the teacher chose knowing p: an encoder can read p back from the teacher's own
    behaviour and score well there while telling its student nothing. Here the history is the student's own.
    Reports the encoder's and the trivial predictor's (``priv_mean``: the layer-space mean p of the training
    data) MSE over all steps and over the first ``early_steps`` steps, and their ratios."""
    data = collect_encoder_dataset(env, teacher, episodes, seed, behaviour=student)
    teacher_encoder = _check_teacher(teacher)
    early = data.first_steps(early_steps)

    def trivial(part: EncoderDataset) -> float:
        return float(_masked_mse(teacher_encoder.encode(part.obs, priv_mean.expand_as(part.priv)), part))

    report = {"episodes": float(episodes), "loss": float(encoder_loss(encoder, data)), "trivial_loss": trivial(data),
              "early_loss": float(encoder_loss(encoder, early)), "early_trivial_loss": trivial(early)}
    report["loss_ratio_to_trivial"] = report["loss"] / report["trivial_loss"]
    report["early_loss_ratio_to_trivial"] = report["early_loss"] / report["early_trivial_loss"]
    return report


def mean_raw_priv(dataset: EncoderDataset, teacher: Actor) -> np.ndarray:
    """The mean privileged information p_mean of the dataset in raw units (for the mean-PI teacher)."""
    mean = dataset.priv[dataset.mask].mean(dim=0).double()
    if teacher.priv_norm is not None:  # undo the standardization (the mean is inside the clip range)
        norm = teacher.priv_norm
        mean = mean * torch.sqrt(norm.var + NORM_EPS) + norm.running_mean
    return mean.float().numpy()
