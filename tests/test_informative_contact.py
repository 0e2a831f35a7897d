"""When a hand's action tells the training objects apart: the information box and the probe event."""

import numpy as np
import pytest

from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.evaluation.episodes import controller_commands, tell_object_knowledge
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.task.env import TransportEnv
from hybrid_transport.task.informative_contact import hand_probes_object, in_object_frame, information_box


def test_the_information_box_bounds_every_object_with_the_margin():
    scenario = load_scenario(scenarios_dir() / "train.toml")
    specs = [scenario.catalog[name] for name in scenario.objects.names]
    box = information_box(specs, margin=0.01)
    for spec in specs:
        lowest, highest = spec.bounds()
        assert np.all(box[0] <= lowest - 0.01 + 1e-12) and np.all(box[1] >= highest + 0.01 - 1e-12)
    # tight: each face touches some object's box
    assert np.allclose(box[0], np.min([s.bounds()[0] for s in specs], axis=0) - 0.01)
    assert np.allclose(box[1], np.max([s.bounds()[1] for s in specs], axis=0) + 0.01)
    with pytest.raises(ValueError, match="at least one object"):
        information_box([])


def test_a_hand_probes_only_where_objects_can_be_and_only_when_it_closes_or_touches():
    box = np.array([[-0.4, -0.1, -0.05], [0.4, 0.1, 0.05]])
    turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # object turned 90 degrees about z
    obj_pos = np.array([[1.0, 2.0, 0.5]])
    # robot 0: 0.35 m along the object's long axis (world y after the turn); robot 1: 0.35 m along world x
    ee = obj_pos[:, None, :] + np.array([[[0.0, 0.35, 0.0], [0.35, 0.0, 0.0]]])
    local = in_object_frame(ee, obj_pos, turn[None])
    assert np.allclose(local, [[[0.35, 0.0, 0.0], [0.0, -0.35, 0.0]]])
    closed = np.array([[[True, True], [True, True]]])
    no_force = np.zeros((1, 2, 2, 3))
    probes = hand_probes_object(local, box, closed, no_force, contact_force=1.0)
    assert probes.tolist() == [[True, False]]  # robot 1 is 0.35 m across the object: outside the box
    open_hands = np.zeros((1, 2, 2), dtype=bool)
    assert not hand_probes_object(local, box, open_hands, no_force, 1.0).any()
    touch = no_force.copy()
    touch[0, 0, 1] = [0.0, 0.0, 2.0]  # robot 0's right pad pressed on a surface
    assert hand_probes_object(local, box, open_hands, touch, 1.0).tolist() == [[True, False]]


def test_closing_the_hands_at_home_is_no_probe_and_the_blind_grasp_is():
    """The event depends on where the hand acts: the grippers closed at the home pose, away from the object, never
    probe; the blind scripted controller's hands probe the bar once they close on it, and not before."""
    scenario = load_scenario(scenarios_dir() / "eval_seen.toml")
    from controllers.registry import controller_factory
    from hybrid_transport.evaluation.episodes import object_scenario

    bar = object_scenario(scenario, "bar", 2)
    with TransportEnv(bar, num_envs=2) as env:
        env.reset(seed=1)
        close = np.zeros((2, 2, 6))
        close[..., 5] = 1.0  # full gripper torque, closing
        out = None
        for _ in range(20):
            out = env.step(close)
            assert not out.info["hand_probes_object"].any()
        assert out is not None and out.obs[..., 9:11].all()  # the fingers did close fully (on air)

        controller = controller_factory("scripted", bar)()
        out = env.reset(seed=1)
        controller.reset(2)
        tell_object_knowledge(controller, env, None)
        first_probe = np.full((2, 2), -1)
        first_squeeze = np.full((2, 2), -1)
        for t in range(120):
            out = env.step(controller_commands(controller, out))
            probes = out.info["hand_probes_object"]
            first_probe[(first_probe < 0) & probes] = t
            squeeze = env._kinematics()["squeeze"]
            first_squeeze[(first_squeeze < 0) & squeeze] = t
        assert np.all(first_probe > 10)  # not at the start: the hands are away and open
        assert np.all((first_squeeze >= 0) & (first_probe <= first_squeeze))
