"""What the stages of one training run share: its folder, scenario, experiment, method, seed and environment."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hybrid_transport.config.scenario import Scenario
from learning.runs.experiment import Experiment
from learning.runs.seeds import seed_base
from learning.runs.training_log import RolloutMonitor


@dataclass(frozen=True)
class RunContext:
    """One run = (experiment, method, seed) in ``run_dir`` on ``scenario`` (the experiment's, or a test's)."""

    run_dir: Path
    scenario: Scenario
    experiment: Experiment
    method: str
    seed: int
    env: RolloutMonitor
    progress: bool = True
    provenance: dict[str, Any] = field(default_factory=dict)
    steps_before: int = 0  # environment steps of earlier stages (for the log's total_env_steps)
    seed_ranges_before: tuple[tuple[int, int], ...] = ()

    @property
    def seed_base(self) -> int:
        return seed_base(self.seed)

    def log(self, message: str) -> None:
        """A line for the user (with progress on), and always one in ``run_dir/run.log``."""
        if self.progress:
            print(message)
        with open(self.run_dir / "run.log", "a") as stream:
            stream.write(message + "\n")
