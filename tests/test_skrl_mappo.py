"""The README's training example: skrl's MAPPO trains through the PettingZoo adapter (tiny budget)."""

from __future__ import annotations

import math

import pytest
import torch

pytest.importorskip("skrl", reason="the training example needs the 'skrl' extra")

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # noqa: E402

from hybrid_transport.config.scenario import load_scenario  # noqa: E402
from learning.skrl_mappo import SkrlMappoConfig, main, train  # noqa: E402

ROLLOUTS = 32


def test_skrl_mappo_trains_through_the_parallel_env(tmp_path):
    config = SkrlMappoConfig(timesteps=2 * ROLLOUTS, rollouts=ROLLOUTS, learning_epochs=2, mini_batches=2)
    folder = train(load_scenario("scenarios/quickstart.toml"), config, tmp_path)

    events = EventAccumulator(str(folder))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    for tag in (f"Loss / {loss} loss ({robot})" for loss in ("Policy", "Value") for robot in ("robot_0", "robot_1")):
        values = [event.value for event in events.Scalars(tag)] if tag in tags else []
        assert values and all(math.isfinite(v) for v in values), f"no finite '{tag}' logged: {sorted(tags)}"

    # One checkpoint per update: the second update changed both robots' policies.
    first = torch.load(folder / "checkpoints" / f"agent_{ROLLOUTS}.pt", weights_only=True)
    second = torch.load(folder / "checkpoints" / f"agent_{2 * ROLLOUTS}.pt", weights_only=True)
    for robot in ("robot_0", "robot_1"):
        before, after = first[robot]["policy"], second[robot]["policy"]
        assert before.keys() == after.keys()
        assert any(not torch.equal(before[k], after[k]) for k in before), f"{robot}'s policy did not change"


def test_skrl_mappo_refuses_a_budget_below_one_update(capsys):
    with pytest.raises(ValueError, match="timesteps >= rollouts"):
        SkrlMappoConfig(timesteps=10, rollouts=20)
    assert main(["scenarios/quickstart.toml", "--timesteps", "10", "--rollouts", "20"]) == 2
    assert "error: need timesteps >= rollouts" in capsys.readouterr().err
