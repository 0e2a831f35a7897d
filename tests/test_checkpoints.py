"""Checkpoint files: atomic writes, weights_only loads, run-settings checks."""

import json

import pytest
import torch

from learning.ppo.networks import build_actor
from learning.runs.checkpoints import (
    CHECKPOINT_FORMAT,
    check_run_settings,
    load_checkpoint,
    resolve_policy_path,
    save_checkpoint,
)


def test_round_trip_through_weights_only_load(tmp_path):
    actor = build_actor(27, 8, 6)
    state = {"actor": actor.state_dict(), "step": 3, "name": "x", "ranges": [[1, 2]], "flag": True, "none": None}
    path = save_checkpoint(tmp_path / "a.pt", state)
    raw = torch.load(path, weights_only=True)  # what any reader can do, no code executed
    assert raw["format"] == CHECKPOINT_FORMAT
    loaded = load_checkpoint(path)
    assert loaded["step"] == 3 and loaded["ranges"] == [[1, 2]] and loaded["flag"] is True and loaded["none"] is None
    for key, tensor in actor.state_dict().items():
        assert torch.equal(loaded["actor"][key], tensor)


def test_failed_write_keeps_the_previous_checkpoint_and_leaves_no_temporary(tmp_path):
    path = save_checkpoint(tmp_path / "a.pt", {"step": 1})

    class Unpicklable:
        def __reduce__(self):
            raise RuntimeError("cannot pickle")

    with pytest.raises(RuntimeError, match="cannot pickle"):
        save_checkpoint(path, {"step": 2, "bad": Unpicklable()})
    assert load_checkpoint(path)["step"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.pt"]


def test_load_refuses_missing_files_and_foreign_pickles(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match="not a hybrid_transport checkpoint"):
        load_checkpoint(tmp_path / "foreign.pt")


def test_resolve_policy_path_prefers_the_finished_policy(tmp_path):
    with pytest.raises(ValueError, match="neither"):
        resolve_policy_path(tmp_path)
    save_checkpoint(tmp_path / "latest.pt", {"step": 1})
    assert resolve_policy_path(tmp_path).name == "latest.pt"
    save_checkpoint(tmp_path / "policy.pt", {"step": 2})
    assert resolve_policy_path(tmp_path).name == "policy.pt"
    assert resolve_policy_path(tmp_path / "latest.pt").name == "latest.pt"


def test_run_settings_must_agree_except_free_keys(tmp_path):
    settings = {"method": "dereco", "seed": 0, "steps": 100}
    check_run_settings(tmp_path, settings, free_keys=("steps",))
    assert json.loads((tmp_path / "run.json").read_text()) == settings
    check_run_settings(tmp_path, {**settings, "steps": 500}, free_keys=("steps",))  # a new budget is fine
    assert json.loads((tmp_path / "run.json").read_text())["steps"] == 500
    with pytest.raises(ValueError, match="seed"):
        check_run_settings(tmp_path, {**settings, "seed": 1}, free_keys=("steps",))


def test_a_setting_added_after_the_run_started_agrees_at_its_default_only(tmp_path):
    check_run_settings(tmp_path, {"method": "dereco", "seed": 0})  # recorded before "delay" existed
    defaults = {"delay": 0.0}
    check_run_settings(tmp_path, {"method": "dereco", "seed": 0, "delay": 0.0}, defaults=defaults)
    assert json.loads((tmp_path / "run.json").read_text())["delay"] == 0.0  # now recorded
    other = tmp_path / "other"
    check_run_settings(other, {"method": "dereco", "seed": 0})
    with pytest.raises(ValueError, match="delay"):
        check_run_settings(other, {"method": "dereco", "seed": 0, "delay": 0.5}, defaults=defaults)
