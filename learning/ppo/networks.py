"""Actor and critic networks of DeReCo (paper, Experiment section, "Network Architecture").

Both networks have two input streams whose outputs are concatenated and passed through two more FC layers::

    g = ReLU(W_e [o, p] + b_e)          encoder (FC, 128)     critic: encoder input [o_i, o_j, p]
    f = ReLU(W_o o + b_o)               observation FC (128)  (o = o_i, the agent's own observation)
    h = ReLU(W_2 ReLU(W_1 [g, f] + b_1) + b_2)                two FC layers of 128
    actor:  mu = tanh(W_mu h + b_mu),  a ~ N(mu, diag(exp(2 log_std)))   log_std learned, state independent
    critic: V = W_v h + b_v                                              (linear output)

The encoder output g is what stage 2 learns to reconstruct and what stage 3 swaps: the actor holds its encoder
as a replaceable :class:`Encoder` module, either

- :class:`FeedForwardEncoder`: the FC layer of (o, p), or of o alone for the actors without privileged
  information (PI), or
- :class:`LSTMEncoder`: a one-layer LSTM (128 units) over the observation history o_1..o_t followed by a linear
  read-out, ``g_hat_t = W_r h_t + b_r``. The read-out is needed because LSTM hidden states lie in (-1, 1) while
  the stage-1 target g is a ReLU output in [0, inf). It is both the stage-2 adaptive encoder and the encoder of
  the recurrent baselines, or
- :class:`PrivilegedLSTMEncoder`: the same LSTM reads the history but its read-out estimates the privileged
  information, ``p_hat_t = W_r h_t + b_r``, which then goes through the stage-1 encoder layer (copied, frozen):
  ``g_hat_t = ReLU(W_e [o_t, p_hat_t] + b_e)``. Its outputs are teacher embeddings of some object by
  construction; the trivial predictor g(o_t, mean p) is the point where it knows nothing about the object.

Input normalization (``normalize_inputs``): the actor standardizes o (and p) with running statistics
(:class:`learning.ppo.input_norm.RunningNorm`) before every layer, the encoder included, and the critic its whole
input (o_i, o_j, p). The statistics are buffers of the network, so a checkpoint carries them.

Parameter sharing: the two robots share ONE actor and ONE critic. Each agent is a separate row of the batch and
feeds its own observation (and, for the critic, concat(o_i, o_j, p) from its own point of view). The robots are
identical and the task is symmetric under swapping them, so a shared policy loses nothing, halves the parameter
count and doubles the data per parameter; it is also the MAPPO paper's default.

Configurations used by the experiments (see :func:`build_actor`, :func:`build_critic`)::

    method                 actor encoder                   critic
    stage 1 / MAPPO w PI   FeedForwardEncoder(o, p)        with PI
    MAPPO w/o PI           FeedForwardEncoder(o)           without PI  (encoder of (o_i, o_j))
    MAPPO w/o PI + LSTM    LSTMEncoder(o history)          without PI
    MAPPO w/o AE           FeedForwardEncoder(o)           with PI
    MAPPO w/o AE + LSTM    LSTMEncoder(o history)          with PI
    stage 3 (DeReCo)       stage-1 actor, encoder replaced by the frozen stage-2 LSTMEncoder; stage-1 critic

Initialization is orthogonal with zero biases: gain sqrt(2) for hidden (ReLU) layers, 0.01 for the actor's mean
layer, 1 for the critic's output and for the LSTM and the read-out.

Shapes: sequence inputs are time-major, (L, B, ...); a single step is L = 1. A recurrent state is one tensor of
shape (B, state_dim) (for the LSTM, concat(h, c), state_dim = 2 * 128); feed-forward encoders have state_dim 0.
"""

from __future__ import annotations

import abc
import math

import torch
from torch import nn

from learning.ppo.input_norm import RunningNorm

HIDDEN_SIZE = 128
HIDDEN_GAIN = math.sqrt(2.0)
ACTOR_OUTPUT_GAIN = 0.01
CRITIC_OUTPUT_GAIN = 1.0
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def orthogonal_linear(in_dim: int, out_dim: int, gain: float) -> nn.Linear:
    """A Linear layer with an orthogonal weight scaled by ``gain`` (W W^T = gain^2 I when out <= in) and zero bias."""
    layer = nn.Linear(in_dim, out_dim)
    nn.init.orthogonal_(layer.weight, gain=gain)
    nn.init.zeros_(layer.bias)
    return layer


def _check_positive(name: str, value: int) -> None:
    if value <= 0:
        raise ValueError(f"{name} must be positive, got {value}")


class Encoder(nn.Module, abc.ABC):
    """A swappable encoder producing the object-dependent representation g (out_dim) of an agent.

    Subclasses set ``out_dim`` (size of g), ``state_dim`` (size of the recurrent state, 0 if feed-forward) and
    ``uses_priv`` (whether p is read).
    """

    out_dim: int
    state_dim: int
    uses_priv: bool

    @property
    def is_recurrent(self) -> bool:
        return self.state_dim > 0

    def initial_state(self, batch_size: int, device: torch.device | None = None) -> torch.Tensor:
        """The zero recurrent state, shape (batch_size, state_dim)."""
        return torch.zeros(batch_size, self.state_dim, device=device)

    @abc.abstractmethod
    def forward(
        self, obs: torch.Tensor, priv: torch.Tensor | None, state: torch.Tensor, episode_starts: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Encode a sequence.

        Args:
            obs: (L, B, obs_dim) observations.
            priv: (L, B, priv_dim) privileged information, or None for encoders that do not read it.
            state: (B, state_dim) recurrent state before the first step.
            episode_starts: (L, B) bool; where True the state is reset to zero before that step is processed.

        Returns:
            g of shape (L, B, out_dim) and the state after the last step, (B, state_dim).
        """


class FeedForwardEncoder(Encoder):
    """g = ReLU(W [o, p] + b), one FC layer; with ``priv_dim = 0`` it reads o alone (actors without PI)."""

    def __init__(self, obs_dim: int, priv_dim: int, out_dim: int = HIDDEN_SIZE) -> None:
        super().__init__()
        _check_positive("obs_dim", obs_dim)
        _check_positive("out_dim", out_dim)
        if priv_dim < 0:
            raise ValueError(f"priv_dim must be >= 0, got {priv_dim}")
        self.obs_dim = obs_dim
        self.priv_dim = priv_dim
        self.out_dim = out_dim
        self.state_dim = 0
        self.uses_priv = priv_dim > 0
        self.layer = orthogonal_linear(obs_dim + priv_dim, out_dim, HIDDEN_GAIN)

    def encode(self, obs: torch.Tensor, priv: torch.Tensor | None = None) -> torch.Tensor:
        """g for inputs of any leading shape: obs (..., obs_dim), priv (..., priv_dim) if ``uses_priv``."""
        if obs.shape[-1] != self.obs_dim:
            raise ValueError(f"obs has last dimension {obs.shape[-1]}, expected {self.obs_dim}")
        if self.uses_priv:
            if priv is None:
                raise ValueError("this encoder reads privileged information but priv is None")
            if priv.shape[-1] != self.priv_dim:
                raise ValueError(f"priv has last dimension {priv.shape[-1]}, expected {self.priv_dim}")
            obs = torch.cat([obs, priv], dim=-1)
        return torch.relu(self.layer(obs))

    def forward(
        self, obs: torch.Tensor, priv: torch.Tensor | None, state: torch.Tensor, episode_starts: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        return self.encode(obs, priv), state


class LSTMEncoder(Encoder):
    """g_hat_t = W_r h_t + b_r with (h_t, c_t) = LSTM(o_t, (h_{t-1}, c_{t-1})), (h, c) reset to 0 at episode starts.

    The state tensor is concat(h, c), shape (B, 2 * hidden_size).
    """

    def __init__(self, obs_dim: int, hidden_size: int = HIDDEN_SIZE, out_dim: int = HIDDEN_SIZE) -> None:
        super().__init__()
        _check_positive("obs_dim", obs_dim)
        _check_positive("hidden_size", hidden_size)
        _check_positive("out_dim", out_dim)
        self.obs_dim = obs_dim
        self.hidden_size = hidden_size
        self.out_dim = out_dim
        self.state_dim = 2 * hidden_size
        self.uses_priv = False
        self.lstm = nn.LSTM(obs_dim, hidden_size, num_layers=1)
        for name, parameter in self.lstm.named_parameters():
            if name.startswith("weight"):
                nn.init.orthogonal_(parameter)
            else:
                nn.init.zeros_(parameter)
        self.readout = orthogonal_linear(hidden_size, out_dim, 1.0)

    def forward(
        self, obs: torch.Tensor, priv: torch.Tensor | None, state: torch.Tensor, episode_starts: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        if obs.dim() != 3 or obs.shape[-1] != self.obs_dim:
            raise ValueError(f"obs must have shape (L, B, {self.obs_dim}), got {tuple(obs.shape)}")
        length, batch = obs.shape[0], obs.shape[1]
        if episode_starts.shape != (length, batch):
            raise ValueError(f"episode_starts has shape {tuple(episode_starts.shape)}, expected {(length, batch)}")
        if state.shape != (batch, self.state_dim):
            raise ValueError(f"state has shape {tuple(state.shape)}, expected {(batch, self.state_dim)}")
        h, c = state[:, : self.hidden_size], state[:, self.hidden_size :]
        # Run the LSTM over maximal segments without resets inside; reset the rows that start an episode.
        later_resets = (episode_starts[1:].any(dim=1).nonzero().flatten() + 1).tolist()
        boundaries = [0, *later_resets, length]
        outputs = []
        for begin, end in zip(boundaries[:-1], boundaries[1:]):
            keep = (~episode_starts[begin]).unsqueeze(-1).to(obs.dtype)
            out, (h_n, c_n) = self.lstm(obs[begin:end], ((h * keep).unsqueeze(0), (c * keep).unsqueeze(0)))
            h, c = h_n[0], c_n[0]
            outputs.append(out)
        return self.readout(torch.cat(outputs, dim=0)), torch.cat([h, c], dim=-1)


class PrivilegedLSTMEncoder(Encoder):
    """g_hat_t = ReLU(W_e [o_t, p_hat_t] + b_e), p_hat_t = W_r h_t + b_r from an LSTM over o_1..o_t.

    ``layer`` is the stage-1 encoder layer (W_e, b_e): copy the teacher's weights into it and keep it frozen
    (:meth:`from_teacher`). The state is the LSTM's, concat(h, c).
    """

    def __init__(self, obs_dim: int, priv_dim: int, hidden_size: int = HIDDEN_SIZE, out_dim: int = HIDDEN_SIZE) -> None:
        super().__init__()
        _check_positive("priv_dim", priv_dim)
        self.obs_dim = obs_dim
        self.priv_dim = priv_dim
        self.hidden_size = hidden_size
        self.out_dim = out_dim
        self.history = LSTMEncoder(obs_dim, hidden_size, priv_dim)
        self.layer = FeedForwardEncoder(obs_dim, priv_dim, out_dim)
        self.state_dim = self.history.state_dim
        self.uses_priv = False

    @classmethod
    def from_teacher(cls, teacher_encoder: FeedForwardEncoder, hidden_size: int = HIDDEN_SIZE) -> PrivilegedLSTMEncoder:
        """A new encoder whose (frozen) output layer is a copy of the teacher's encoder layer."""
        if not teacher_encoder.uses_priv:
            raise ValueError("the teacher's encoder must read privileged information")
        encoder = cls(teacher_encoder.obs_dim, teacher_encoder.priv_dim, hidden_size, teacher_encoder.out_dim)
        encoder.layer.load_state_dict(teacher_encoder.state_dict())
        for parameter in encoder.layer.parameters():
            parameter.requires_grad_(False)
        return encoder

    def forward(
        self, obs: torch.Tensor, priv: torch.Tensor | None, state: torch.Tensor, episode_starts: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        priv_estimate, state = self.history(obs, None, state, episode_starts)
        return self.layer.encode(obs, priv_estimate), state


def _trunk(in_dim: int, hidden_size: int) -> nn.Sequential:
    """The two FC layers of ``hidden_size`` with ReLU that follow the concatenation [g, f]."""
    return nn.Sequential(
        orthogonal_linear(in_dim, hidden_size, HIDDEN_GAIN),
        nn.ReLU(),
        orthogonal_linear(hidden_size, hidden_size, HIDDEN_GAIN),
        nn.ReLU(),
    )


def diag_gaussian_log_prob(actions: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """log N(a | mu, diag(sigma^2)) = sum_k [-(a_k - mu_k)^2 / (2 sigma_k^2) - log sigma_k - log sqrt(2 pi)]."""
    z = (actions - mean) * torch.exp(-log_std)
    return (-0.5 * z.square() - log_std - _LOG_SQRT_2PI).sum(dim=-1)


def diag_gaussian_entropy(log_std: torch.Tensor) -> torch.Tensor:
    """H = sum_k [0.5 + log sqrt(2 pi) + log sigma_k] (a scalar: the std does not depend on the state)."""
    return (0.5 + _LOG_SQRT_2PI + log_std).sum()


class Actor(nn.Module):
    """Gaussian policy pi(a | o, p) with a tanh-bounded mean and a learned state-independent log-std.

    The actor is ``encoder`` (swappable, see :meth:`replace_encoder`) plus the observation FC, the two trunk FC
    layers, the tanh mean layer and ``log_std``; replacing the encoder leaves all of the latter untouched.
    """

    def __init__(
        self,
        encoder: Encoder,
        obs_dim: int,
        act_dim: int,
        hidden_size: int = HIDDEN_SIZE,
        init_log_std: float = 0.0,
        *,
        priv_dim: int = 0,
        normalize_inputs: bool = False,
    ) -> None:
        super().__init__()
        _check_positive("obs_dim", obs_dim)
        _check_positive("act_dim", act_dim)
        _check_positive("hidden_size", hidden_size)
        self.obs_dim = obs_dim
        self.act_dim = act_dim
        self.encoder = encoder
        self.obs_norm = RunningNorm(obs_dim) if normalize_inputs else None
        self.priv_norm = RunningNorm(priv_dim) if normalize_inputs and priv_dim > 0 else None
        self.obs_layer = orthogonal_linear(obs_dim, hidden_size, HIDDEN_GAIN)
        self.trunk = _trunk(encoder.out_dim + hidden_size, hidden_size)
        self.mean_layer = orthogonal_linear(hidden_size, act_dim, ACTOR_OUTPUT_GAIN)
        self.log_std = nn.Parameter(torch.full((act_dim,), float(init_log_std)))

    @property
    def is_recurrent(self) -> bool:
        return self.encoder.is_recurrent

    @property
    def state_dim(self) -> int:
        return self.encoder.state_dim

    def initial_state(self, batch_size: int, device: torch.device | None = None) -> torch.Tensor:
        return self.encoder.initial_state(batch_size, device)

    def normalize(
        self, obs: torch.Tensor, priv: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(o, p) as the layers see them: standardized when the actor normalizes its inputs, else unchanged."""
        if self.obs_norm is not None:
            obs = self.obs_norm(obs)
        if priv is not None and self.priv_norm is not None:
            priv = self.priv_norm(priv)
        return obs, priv

    @torch.no_grad()
    def update_input_norm(self, obs: torch.Tensor, priv: torch.Tensor | None) -> None:
        """Merge a batch of raw inputs into the normalizers' statistics (no-op without normalization)."""
        if self.obs_norm is not None:
            self.obs_norm.update(obs)
        if priv is not None and self.priv_norm is not None:
            self.priv_norm.update(priv)

    def encode(self, obs: torch.Tensor, priv: torch.Tensor | None = None) -> torch.Tensor:
        """The representation g = encoder(o, p) of raw inputs (stage-2 target); feed-forward encoders only."""
        if not isinstance(self.encoder, FeedForwardEncoder):
            raise ValueError("encode(o, p) needs a feed-forward encoder; call actor.encoder(...) with a state")
        return self.encoder.encode(*self.normalize(obs, priv))

    def forward(
        self, obs: torch.Tensor, priv: torch.Tensor | None, state: torch.Tensor, episode_starts: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Action mean (L, B, act_dim) in [-1, 1] and the encoder state after the sequence (see :class:`Encoder`)."""
        obs, priv = self.normalize(obs, priv)
        g, state = self.encoder(obs, priv, state, episode_starts)
        f = torch.relu(self.obs_layer(obs))
        mean = torch.tanh(self.mean_layer(self.trunk(torch.cat([g, f], dim=-1))))
        return mean, state

    def log_prob(self, actions: torch.Tensor, mean: torch.Tensor) -> torch.Tensor:
        return diag_gaussian_log_prob(actions, mean, self.log_std)

    def entropy(self) -> torch.Tensor:
        return diag_gaussian_entropy(self.log_std)

    def replace_encoder(self, encoder: Encoder) -> None:
        """Swap the encoder (stage 3: the stage-2 LSTM); the new one must produce g of the same size."""
        if encoder.out_dim != self.encoder.out_dim:
            raise ValueError(
                f"new encoder outputs {encoder.out_dim} features, the actor expects {self.encoder.out_dim}"
            )
        self.encoder = encoder

    def freeze_encoder(self) -> None:
        """Stop training the encoder: its parameters get requires_grad = False (optimizers built later skip them)."""
        for parameter in self.encoder.parameters():
            parameter.requires_grad_(False)

    def trainable_parameters(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]


class Critic(nn.Module):
    """Centralized value V(o_i, o_j, p) of agent i; reads the critic input concat(o_i, o_j, p).

    With ``uses_priv = False`` the p part of the input is ignored (encoder of (o_i, o_j) only).
    """

    def __init__(self, obs_dim: int, priv_dim: int, uses_priv: bool = True, hidden_size: int = HIDDEN_SIZE,
                 *, normalize_inputs: bool = False) -> None:
        super().__init__()
        _check_positive("obs_dim", obs_dim)
        _check_positive("hidden_size", hidden_size)
        if priv_dim < 0:
            raise ValueError(f"priv_dim must be >= 0, got {priv_dim}")
        self.obs_dim = obs_dim
        self.priv_dim = priv_dim
        self.uses_priv = uses_priv and priv_dim > 0
        self.input_dim = 2 * obs_dim + priv_dim
        self.encoder = FeedForwardEncoder(2 * obs_dim, priv_dim if self.uses_priv else 0, hidden_size)
        self.obs_layer = orthogonal_linear(obs_dim, hidden_size, HIDDEN_GAIN)
        self.trunk = _trunk(2 * hidden_size, hidden_size)
        self.value_layer = orthogonal_linear(hidden_size, 1, CRITIC_OUTPUT_GAIN)
        self.input_norm = RunningNorm(self.input_dim) if normalize_inputs else None

    @torch.no_grad()
    def update_input_norm(self, critic_obs: torch.Tensor) -> None:
        """Merge a batch of raw critic inputs into the normalizer's statistics (no-op without normalization)."""
        if self.input_norm is not None:
            self.input_norm.update(critic_obs)

    def forward(self, critic_obs: torch.Tensor) -> torch.Tensor:
        """Values of shape critic_obs.shape[:-1] from critic_obs (..., 2 * obs_dim + priv_dim)."""
        if critic_obs.shape[-1] != self.input_dim:
            raise ValueError(f"critic_obs has last dimension {critic_obs.shape[-1]}, expected {self.input_dim}")
        if self.input_norm is not None:
            critic_obs = self.input_norm(critic_obs)
        joint_obs = critic_obs[..., : 2 * self.obs_dim]
        priv = critic_obs[..., 2 * self.obs_dim :] if self.uses_priv else None
        g = self.encoder.encode(joint_obs, priv)
        f = torch.relu(self.obs_layer(critic_obs[..., : self.obs_dim]))
        return self.value_layer(self.trunk(torch.cat([g, f], dim=-1))).squeeze(-1)


def build_actor(
    obs_dim: int,
    priv_dim: int,
    act_dim: int,
    *,
    uses_priv: bool = True,
    recurrent: bool = False,
    hidden_size: int = HIDDEN_SIZE,
    init_log_std: float = 0.0,
    normalize_inputs: bool = False,
    privileged_readout: bool = False,
) -> Actor:
    """Actor of the table in the module doc: FC encoder of (o, p) or of o, or an LSTM encoder of the o history
    (``privileged_readout``: a :class:`PrivilegedLSTMEncoder`, whose layer weights come from a teacher)."""
    if recurrent and uses_priv:
        raise ValueError("the LSTM encoder reads the observation history only: use recurrent=True with uses_priv=False")
    if privileged_readout and not recurrent:
        raise ValueError("privileged_readout is an LSTM encoder option: it needs recurrent=True")
    encoder: Encoder
    if privileged_readout:
        encoder = PrivilegedLSTMEncoder(obs_dim, priv_dim, hidden_size, hidden_size)
    elif recurrent:
        encoder = LSTMEncoder(obs_dim, hidden_size, hidden_size)
    else:
        encoder = FeedForwardEncoder(obs_dim, priv_dim if uses_priv else 0, hidden_size)
    norm_priv_dim = priv_dim if uses_priv else 0
    return Actor(encoder, obs_dim, act_dim, hidden_size, init_log_std, priv_dim=norm_priv_dim,
                 normalize_inputs=normalize_inputs)


def build_critic(obs_dim: int, priv_dim: int, *, uses_priv: bool = True, hidden_size: int = HIDDEN_SIZE,
                 normalize_inputs: bool = False) -> Critic:
    """Critic V(o_i, o_j, p) (``uses_priv``) or V(o_i, o_j)."""
    return Critic(obs_dim, priv_dim, uses_priv, hidden_size, normalize_inputs=normalize_inputs)
