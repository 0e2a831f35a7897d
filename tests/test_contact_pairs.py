"""The scene's collision filtering: the pairs it no longer tests are pairs that never touch.

``tests/data/contact_pairs.json`` holds every geom pair that made a contact, at any physics step, over real
episodes (the scripted and oracle controllers on ``train.toml`` and ``quickstart.toml``, smoothed random actions
on both) and joint-range sweeps of each robot, recorded with the scene *before* it excluded anything (regenerate
with ``python tests/test_contact_pairs.py``: with the exclusions in place it records the same pairs, since an
excluded pair never touches, which the tests here check). The tests hold:

* every recorded contact pair is still tested by the scene's filters;
* every pair the scene excludes stays apart (signed distance > 0) at every physics step of fresh episodes and
  sweeps, so excluding it changes no contact and no trajectory;
* :func:`~hybrid_transport.sim.contact_pairs.sphere_filtered_pairs` holds every pair MuJoCo made a contact for.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import mujoco
import numpy as np

from controllers.registry import controller_factory
from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.sim.contact_pairs import (
    candidate_geom_pairs,
    excluded_geom_pairs,
    pair_names,
    sphere_filtered_pairs,
)
from hybrid_transport.sim.object_catalog import load_catalog
from hybrid_transport.sim.scene import HOME_QPOS, EpisodeParams, SceneConfig, build_scene
from hybrid_transport.task.env import TransportEnv

RECORDED_PAIRS = Path(__file__).parent / "data" / "contact_pairs.json"
#: (scenario file, controller): each runs one full episode of ``_ENVS`` environments, run k seeded with k
RECORDED_RUNS = tuple(itertools.product(("train.toml", "quickstart.toml"), ("scripted", "oracle", "random")))
_ENVS = 4
_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
#: the servo setpoints may run this far past each arm joint's limits (hsr.xml's actrange), fingers to their stops
_SWEEP_RANGES = {"arm_lift_joint": (-0.1, 0.79), "arm_flex_joint": (-2.82, 0.2), "wrist_flex_joint": (-2.12, 1.42),
                 "hand_l_finger_joint": (0.0, 0.065), "hand_r_finger_joint": (0.0, 0.065)}


def _episode_states(scenario_name: str, controller_name: str, seed: int, steps: int | None = None,
                    envs: int = _ENVS, objects: list | None = None) -> Iterator[tuple[mujoco.MjModel, np.ndarray]]:
    """``(model, states)`` per control step and environment: the full-physics states of its physics steps;
    the episodes' objects are appended to ``objects`` when given."""
    scenario = load_scenario(scenarios_dir() / scenario_name)
    scenario = scenario.replace(sim=dataclasses.replace(scenario.sim, num_envs=envs, threads=1))
    controller = controller_factory(controller_name, scenario, {})()
    with TransportEnv(scenario) as env:
        out = env.reset(seed=seed)
        if objects is not None:
            objects.extend(params.object_name for params in env.episode_params)
        controller.reset(envs)
        if getattr(controller, "uses_object_knowledge", False):
            controller.inform(env.object_knowledge())
        for _ in range(env.episode_steps if steps is None else steps):
            out = env.step(controller.act(out.obs))
            for k in range(envs):
                yield env.models[k], env._rollout_state[k]
            if out.done.any():
                return


def _sweep_states() -> Iterator[tuple[mujoco.MjModel, np.ndarray]]:
    """Each robot alone moving its arm and fingers over a grid of ``_SWEEP_RANGES`` (the other robot at home,
    the bar on a 0.3 m table, the lowest the scenarios draw), as full-physics states (kinematics only)."""
    scene = build_scene()
    model = scene.make_model()
    data = mujoco.MjData(model)
    scene.apply_episode(model, data, EpisodeParams("bar", 0.5, 0.75, 0.3))
    grid = [np.linspace(lo, hi, 7) for lo, hi in _SWEEP_RANGES.values()]
    state = np.zeros(mujoco.mj_stateSize(model, _STATE))
    for robot in scene.robots:
        states = []
        for joints in itertools.product(*grid):
            data.qpos[robot.qpos_adr[3:]] = joints
            mujoco.mj_getState(model, data, state, _STATE)
            states.append(state.copy())
        data.qpos[robot.qpos_adr] = HOME_QPOS
        yield model, np.array(states)


def _contacts(model: mujoco.MjModel, data: mujoco.MjData, state: np.ndarray) -> set[tuple[int, int]]:
    """The geom pairs MuJoCo makes contacts for at ``state`` (``data`` is left at its kinematics)."""
    mujoco.mj_setState(model, data, state, _STATE)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_collision(model, data)
    return {tuple(sorted(int(g) for g in geom)) for geom in data.contact.geom[: data.ncon]}


def _all_states(steps: int | None = None, objects: list | None = None) -> Iterator[tuple[mujoco.MjModel, np.ndarray]]:
    for seed, (scenario_name, controller_name) in enumerate(RECORDED_RUNS):
        yield from _episode_states(scenario_name, controller_name, seed, steps, objects=objects)
    yield from _sweep_states()


def record_contact_pairs() -> dict:
    """Every contact pair (by geom names) over :data:`RECORDED_RUNS` and the sweeps, with its physics-step count."""
    counts: Counter[tuple[str, str]] = Counter()
    objects: list[str] = []
    for model, states in _all_states(objects=objects):
        data = mujoco.MjData(model)
        for state in states:
            for g1, g2 in _contacts(model, data, state):
                counts[(model.geom(g1).name, model.geom(g2).name)] += 1
    return {"runs": [list(run) for run in RECORDED_RUNS], "envs": _ENVS, "episode_objects": dict(Counter(objects)),
            "pairs": [[a, b, n] for (a, b), n in sorted(counts.items())]}


def _all_shapes_scene():
    """The scene with every catalog object (geom names do not depend on which objects a scene holds)."""
    return build_scene(SceneConfig(objects=tuple(load_catalog())))


def test_every_recorded_contact_pair_is_still_tested():
    """Nothing that touched in the scene before the exclusions is excluded now."""
    recorded = json.loads(RECORDED_PAIRS.read_text())
    scene = _all_shapes_scene()
    model = scene.model
    data = mujoco.MjData(model)
    tested = set()
    for name in scene.shapes:  # each shape's geoms are live only in its episodes
        scene.apply_episode(model, data, EpisodeParams(name, 0.5, 0.75, 0.45))
        tested |= set(pair_names(model, candidate_geom_pairs(model)))
    pairs = {(a, b) for a, b, _ in recorded["pairs"]}
    assert {("table_top", "object/bar/0"), ("r0/hand_l_pad", "object/bar/0")} <= pairs  # it saw resting and grasping
    assert pairs <= tested, sorted(pairs - tested)


def test_excluded_pairs_stay_apart_and_mujoco_contacts_pass_the_sphere_filter():
    """At every physics step of fresh episodes (half length) and of the sweeps: each excluded pair's signed
    distance is positive, and every contact MuJoCo makes is between tested pairs that pass the sphere test."""
    closest = np.inf
    pairs = {}  # id(model) -> its excluded and tested pairs, a data, the model (held, so that no id is reused)
    for step_model, states in _all_states(steps=120):
        if id(step_model) not in pairs:
            pairs[id(step_model)] = (excluded_geom_pairs(step_model), candidate_geom_pairs(step_model),
                                     mujoco.MjData(step_model), step_model)
        excluded, tested, data, _ = pairs[id(step_model)]
        assert len(excluded) == 6  # floor against each robot's base cylinder, mast and lift carriage
        for state in states:
            made = _contacts(step_model, data, state)
            assert made <= tested and sphere_filtered_pairs(step_model, data, made) == made
            for g1, g2 in excluded:
                closest = min(closest, mujoco.mj_geomDistance(step_model, data, g1, g2, 1.0, None))
    assert closest > 0.0, closest


if __name__ == "__main__":
    RECORDED_PAIRS.write_text(json.dumps(record_contact_pairs(), indent=1) + "\n")
    print(f"wrote {RECORDED_PAIRS}")
