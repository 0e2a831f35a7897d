"""DeReCo stage 3's actor: the stage-1 actor with its encoder replaced by the frozen stage-2 encoder.

Hard swap (``stage3.blend_iterations = 0``): the actor is a copy of the stage-1 actor whose encoder is the
stage-2 encoder; it reads o alone. Its input normalization is the teacher's (frozen with the encoder, since the
encoder was trained on inputs normalized that way); it has no privileged-information normalizer, reading no p.

Blend (the paper's "progressive removal of privileged information", ``blend_iterations = B > 0``): during
training the representation is

    g_t = (1 - beta_k) g_teacher(o_t, p) + beta_k g_encoder(o_1..o_t),     beta_k = min(1, k / B)

at iteration k (k = 0, 1, ...), with the teacher's encoder layer and normalizer frozen as well. The shipped and
evaluated actor is always the encoder-only one (:func:`deployable`): the blended actor shares every module
with it except the encoder.
"""

from __future__ import annotations

import copy

import torch

from learning.ppo.input_norm import RunningNorm
from learning.ppo.networks import Actor, Encoder, FeedForwardEncoder

BLEND_KEY = "blend_weight"


class BlendedEncoder(Encoder):
    """g = (1 - beta) g_teacher(o, p) + beta g_student(o_1..o_t) (module doc); beta is the buffer ``weight``."""

    weight: torch.Tensor

    def __init__(self, teacher: FeedForwardEncoder, priv_norm: RunningNorm | None, student: Encoder) -> None:
        super().__init__()
        if teacher.out_dim != student.out_dim or not teacher.uses_priv:
            raise ValueError("the blend needs a teacher encoder of (o, p) and a student of the same output size")
        self.teacher = teacher
        self.priv_norm = priv_norm
        self.student = student
        self.out_dim = student.out_dim
        self.state_dim = student.state_dim
        self.uses_priv = True
        self.register_buffer("weight", torch.zeros(()))

    def forward(
        self, obs: torch.Tensor, priv: torch.Tensor | None, state: torch.Tensor, episode_starts: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        g_student, state = self.student(obs, None, state, episode_starts)
        if float(self.weight) >= 1.0:
            return g_student, state
        if priv is None:
            raise ValueError("the blended stage-3 encoder reads the privileged information while beta < 1")
        if self.priv_norm is not None:
            priv = self.priv_norm(priv)
        return (1.0 - self.weight) * self.teacher.encode(obs, priv) + self.weight * g_student, state


def with_encoder(actor: Actor, encoder: Encoder) -> Actor:
    """A second view of ``actor`` that shares all its modules and parameters except the encoder."""
    view = copy.copy(actor)
    view._modules = dict(actor._modules)
    view._parameters = dict(actor._parameters)
    view._buffers = dict(actor._buffers)
    view.encoder = encoder
    return view


def stage3_actor(stage1_actor: Actor, encoder: Encoder) -> Actor:
    """The stage-1 actor (copied) with its encoder replaced by (a copy of) the adaptive encoder (hard swap)."""
    actor = copy.deepcopy(stage1_actor)
    actor.replace_encoder(copy.deepcopy(encoder))
    actor.priv_norm = None
    return actor


def blended_actor(stage1_actor: Actor, deployed: Actor) -> Actor:
    """The training actor of a blend: ``deployed``'s modules, its encoder blended with the teacher's."""
    if not isinstance(stage1_actor.encoder, FeedForwardEncoder):
        raise ValueError("the blend needs the stage-1 actor's feed-forward encoder")
    teacher_encoder = copy.deepcopy(stage1_actor.encoder)
    priv_norm = copy.deepcopy(stage1_actor.priv_norm)
    return with_encoder(deployed, BlendedEncoder(teacher_encoder, priv_norm, deployed.encoder))


def deployable(actor: Actor) -> Actor:
    """The encoder-only actor of a (possibly blended) stage-3 actor."""
    if isinstance(actor.encoder, BlendedEncoder):
        return with_encoder(actor, actor.encoder.student)
    return actor


def set_blend(actor: Actor, iteration: int, blend_iterations: int) -> dict[str, float]:
    """Set beta_k of the module doc for the coming iteration; return it for the log."""
    if not isinstance(actor.encoder, BlendedEncoder):
        return {BLEND_KEY: 1.0}
    weight = min(1.0, iteration / blend_iterations)
    actor.encoder.weight.fill_(weight)
    return {BLEND_KEY: weight}
