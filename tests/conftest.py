"""Shared fixtures: the scene is compiled once per test session (it takes ~15 ms, but the catalog is parsed too);
the robot model and the shipped scenarios the test modules share are built once per module."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from hybrid_transport.config.scenario import Scenario, load_scenario
from hybrid_transport.evaluation.episodes import tell_object_knowledge
from hybrid_transport.kinematics.robot_model import RobotModel
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.sim.object_catalog import load_catalog
from hybrid_transport.sim.scene import SceneConfig, build_scene


def drive_oracle(env, steps: int, seed: int = 4):
    """Yield ``(step, output)`` for ``step = 1 .. steps`` as the object-aware oracle drives every environment of
    ``env`` (a TransportEnv) from a reset at ``seed``."""
    from controllers.oracle import OracleController

    controller = OracleController(env.scenario.sim.control_period)
    out = env.reset(seed=seed)
    controller.reset(env.num_envs)
    tell_object_knowledge(controller, env, None)
    for step in range(1, steps + 1):
        out = env.step(controller.act(out.obs))
        yield step, out


@pytest.fixture(scope="session")
def catalog():
    return load_catalog()


@pytest.fixture(scope="session")
def full_scene(catalog):
    """A scene holding every catalog object (one is active at a time)."""
    return build_scene(SceneConfig(objects=tuple(catalog)), catalog)


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    """One robot's kinematic model, one per test module."""
    return RobotModel()


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    """The shipped training scenario, ``train.toml``."""
    return load_scenario(scenarios_dir() / "train.toml")


@pytest.fixture(scope="module")
def seen() -> Scenario:
    """The shipped evaluation scenario on the seen objects, ``eval_seen.toml``, with 2 environments."""
    scenario = load_scenario(scenarios_dir() / "eval_seen.toml")
    return scenario.replace(sim=dataclasses.replace(scenario.sim, num_envs=2))


@pytest.fixture(scope="module")
def one_torch_thread():
    """Torch on one thread for a module's tests (the train command's setting; MuJoCo takes the other core)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def shortened_scenario_text(name: str, *replacements: tuple[str, str]) -> str:
    """A shipped scenario's text with 1-second episodes and 2 environments (and further replacements)."""
    from hybrid_transport.paths import scenarios_dir

    text = (scenarios_dir() / name).read_text()
    for old, new in (("episode_seconds = 12.0", "episode_seconds = 1.0"), ("num_envs = 32", "num_envs = 2"),
                     *replacements):
        assert old in text, f"{name} no longer has '{old}': update the tests that shorten it"
        text = text.replace(old, new)
    return text


@pytest.fixture
def tiny_experiment(tmp_path):
    """Factory: a shortened train.toml and an experiment of ``iterations`` MAPPO iterations (2 environments x 10
    steps, one epoch, no expert starts, no held-out evaluation) over ``methods`` x ``seeds``, in ``tmp_path``."""

    def write(name: str, methods: list[str], seeds: list[int], iterations: int):
        (tmp_path / "train.toml").write_text(shortened_scenario_text("train.toml"))
        experiment = tmp_path / "experiment.toml"
        experiment.write_text(f"""
name = "{name}"
scenario = "{tmp_path / 'train.toml'}"
methods = {methods!r}
seeds = {seeds!r}
[budget]
steps = {iterations * 20}
checkpoint_every = 1
[mappo]
rollout_length = 10
ppo_epochs = 1
num_minibatches = 1
[expert_starts]
fraction = 0.0
[evaluation]
every = 0
""".replace("'", '"'))
        return experiment

    return write
