"""The ``estimated`` controller as the registry builds it: :class:`controllers.estimated.EstimatedController` with
the :class:`~learning.estimator.model.LearnedEstimator` of a checkpoint (option ``checkpoint``; default the shipped
one, ``checkpoints/estimated/estimator.pt``, trained as its README there says)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from controllers.estimated import EstimatedController, EstimatedOptions
from controllers.transport_plan import PlanParameters
from hybrid_transport.config.schema import file_path
from learning.estimator.model import LearnedEstimator, load_estimator

#: the shipped estimator (the checkout's checkpoints/estimated/)
DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[2] / "checkpoints" / "estimated" / "estimator.pt"


@dataclass(frozen=True)
class LearnedEstimatedOptions(EstimatedOptions):
    """Options of the ``estimated`` controller: :class:`~controllers.estimated.EstimatedOptions` and the estimator."""

    #: an estimator checkpoint (learning.estimator.train); empty: the shipped one; in a scenario file a relative
    #: path is taken from the file's folder
    checkpoint: str = field(default="", metadata=file_path())


class LearnedEstimatedController(EstimatedController):
    """The oracle's plan on the learned estimate of each robot's own observation history."""

    Options = LearnedEstimatedOptions

    def __init__(self, dt: float, plan: PlanParameters | None = None, *, checkpoint: str = "", **options) -> None:
        model, self.training = load_estimator(checkpoint or DEFAULT_CHECKPOINT)
        super().__init__(dt, LearnedEstimator(model), plan, checkpoint=checkpoint, **options)
