"""Watch a controller's episodes live in MuJoCo's interactive viewer.

``hybrid-transport view SCENARIO`` plays episodes of the scenario's controller (or ``--controller``;
``--checkpoint`` alone plays the ``policy`` controller with that checkpoint) in one environment, one after
another, and shows each control step in MuJoCo's passive viewer
(:class:`~hybrid_transport.task.env_rendering.EnvironmentViewer`) at real time, or as fast as they run with
``--fast``; the end of an episode is held for a second. Each episode's object, mass, friction and outcome are
printed as it ends. The episodes are those an environment of the scenario draws from ``--seed`` (the scenario's
objects at random), with the safety filter as the scenario sets it (``--no-safety-filter`` turns it off).
Closing the window ends the command. The viewer needs a display: without one the command is refused in one line
(exit status 2); ``hybrid-transport run SCENARIO --video`` records the episodes as MP4s offscreen instead.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from hybrid_transport.cli.options import add_checkpoint_option, add_scenario_argument, add_trials_option, int_in

if TYPE_CHECKING:
    from hybrid_transport.config.scenario import Scenario

EXAMPLE = "hybrid-transport view scenarios/quickstart.toml --controller scripted --trials 2"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_argument(parser)
    parser.add_argument("--controller", help="controller name (default: the scenario's controller.name, or policy "
                                             "with --checkpoint)")
    add_checkpoint_option(parser, "trained policy for the 'policy' controller (default: the scenario's "
                                  "controller.options_for.policy.checkpoint)")
    add_trials_option(parser, "episodes to play, one after another", default=1)
    parser.add_argument("--seed", type=int_in(0, 2**31 - 1), metavar="N",
                        help="seed of the episodes (default: the scenario's evaluation.seed)")
    parser.add_argument("--no-safety-filter", action="store_true", help="run with the safety filter off")
    parser.add_argument("--no-command-filters", action="store_true",
                        help="run with the scenario's command pipeline off (chain, zones, emergency stop)")
    parser.add_argument("--fast", action="store_true", help="play as fast as the episodes run, not at real time")


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from hybrid_transport.cli.evaluation_options import (
        check_checkpoint_used,
        controller_factories,
        load_checked_scenario,
    )
    from hybrid_transport.task.env_rendering import require_display

    require_display("hybrid-transport view")
    scenario = load_checked_scenario(args)
    name = args.controller or ("policy" if args.checkpoint else scenario.controller.name)
    check_checkpoint_used([name], args, "--controller")
    make = controller_factories(scenario, [name], "--controller", args)[name]
    one_env = scenario.replace(sim=dataclasses.replace(scenario.sim, num_envs=1))
    seed = scenario.evaluation.seed if args.seed is None else args.seed
    played = _play(one_env, name, make, args.trials, seed, safety_filter=False if args.no_safety_filter else None,
                   real_time=not args.fast)
    if played < args.trials:
        print(f"viewer closed after {played} of {args.trials} episodes", file=sys.stderr)
    return 0


def _play(scenario: Scenario, name: str, make: Callable, trials: int, seed: int, *, safety_filter: bool | None,
          real_time: bool) -> int:
    """Play ``trials`` episodes of controller ``name`` (constructor ``make``) in the viewer; the number played
    to their end (fewer when the window is closed)."""
    from hybrid_transport.evaluation.episodes import controller_commands, tell_object_knowledge
    from hybrid_transport.evaluation.video import HOLD_SECONDS
    from hybrid_transport.task.env import TransportEnv
    from hybrid_transport.task.env_api import FINAL_STATE_KEY
    from hybrid_transport.task.env_rendering import EnvironmentViewer
    from hybrid_transport.task.rewards import OUTCOMES

    env = TransportEnv(scenario, safety_filter=safety_filter)
    controller = make()
    played = 0
    try:
        out = env.reset(seed=seed)
        controller.reset(1)
        tell_object_knowledge(controller, env, None)
        viewer = EnvironmentViewer(env, what="hybrid-transport view")
        try:
            params, started = env.episode_params[0], float(env._state[0, 0])
            filter_state = "on" if env.safety_filter_enabled else "off"
            while played < trials and viewer.is_running():
                out = env.step(controller_commands(controller, out))
                done = bool(out.done[0])
                state = out.info[FINAL_STATE_KEY][0] if done else None
                outcome = "running"
                if done:
                    distance = float(out.info["goal_distance"][0])
                    outcome = f"{OUTCOMES[int(out.info['outcome'][0])]} ({distance:.2f} m from the goal)"
                elapsed = float((env._state[0] if state is None else state)[0]) - started
                text = ("controller\nsafety filter\nobject\nmass, friction\ntime\noutcome",
                        f"{name}\n{filter_state}\n{params.object_name}\n{params.mass:.2f} kg, {params.friction:.2f}\n"
                        f"{elapsed:5.2f} s\n{outcome}")
                viewer.show(state, text=text, real_time=real_time)
                if not done:
                    continue
                played += 1
                print(f"episode {played}/{trials}: {params.object_name}, mass {params.mass:.2f} kg, friction "
                      f"{params.friction:.2f}, table {params.table_height:.2f} m: {outcome}", flush=True)
                if real_time:
                    time.sleep(HOLD_SECONDS)
                controller.reset(1, out.done)
                tell_object_knowledge(controller, env, out.done)
                viewer.new_episode()
                params, started = env.episode_params[0], float(env._state[0, 0])
        finally:
            viewer.close()
    finally:
        env.close()
    return played
