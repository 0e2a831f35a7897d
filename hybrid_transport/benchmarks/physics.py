"""Physics step time of the two-robot scene through mujoco.rollout, contacts and slip during a grasp.

Besides the step time it reports the collision work of the grasped state: the geom pairs past MuJoCo's static
filters (``contact_pairs_tested``), those the scene's ``<exclude>`` entries remove (``contact_pairs_excluded``)
and those that also pass the bounding-sphere test there, i.e. run a narrowphase test at that physics step unless
the broadphase drops them (``contact_pairs_sphere_passed``), see :mod:`hybrid_transport.sim.contact_pairs`.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import mujoco
import numpy as np
from mujoco import rollout

from hybrid_transport.cli.options import add_num_envs_option, int_in
from hybrid_transport.sim.analytic_grasp import drive, grasp_and_lift
from hybrid_transport.sim.contact_pairs import candidate_geom_pairs, excluded_geom_pairs, sphere_filtered_pairs
from hybrid_transport.sim.scene import EpisodeParams, SceneConfig, build_scene

NAME = "physics"
REFERENCE_STEP_US = 15.0  # measured on a 2-vCPU machine: two-robot scene, one thread
REFERENCE_STEPS_PER_S_2_THREADS = 100_000.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_num_envs_option(parser, "states rolled out per call (one per environment)", default=64,
                        unit=" states on this machine")
    parser.add_argument("--nstep", type=int_in(1, 1_000_000), default=50, help="physics steps per rollout")
    parser.add_argument("--repeats", type=int_in(1, 1000), default=7)
    parser.add_argument("--grip-study", action="store_true",
                        help="also measure hold slip under pyramidal cones and impratio 1")


def _grasped_state(config: SceneConfig) -> tuple[mujoco.MjModel, mujoco.MjData, object]:
    scene = build_scene(config)
    model = scene.make_model()
    data = mujoco.MjData(model)
    scene.apply_episode(model, data, EpisodeParams("bar", 1.0, 0.5, 0.45))
    grasp_and_lift(scene, model, data, "bar", grip=0.75, lift_height=0.3)
    return model, data, scene


def _hold_slip_mm(config: SceneConfig) -> float:
    model, data, scene = _grasped_state(config)

    def relative():
        mid = (data.site_xpos[scene.robots[0].ee_site] + data.site_xpos[scene.robots[1].ee_site]) / 2
        return data.xpos[scene.object_body] - mid

    start = relative()
    hold = [data.act[model.actuator_actadr[r.velocity_actuators]].copy() for r in scene.robots]
    drive(scene, model, data, hold, grip=0.75, seconds=5.0)
    return float(np.linalg.norm(relative() - start) * 1000)


def _step_time_us(model, data, batch: int, nstep: int, threads: int, repeats: int) -> float:
    state_spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.zeros(mujoco.mj_stateSize(model, state_spec))
    mujoco.mj_getState(model, data, state, state_spec)
    initial = np.tile(state, (batch, 1))
    control = np.tile(data.ctrl, (batch, nstep, 1))
    datas = [mujoco.MjData(model) for _ in range(threads)]
    with rollout.Rollout(nthread=threads) as runner:
        runner.rollout(model, datas, initial, control)  # warm-up
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            runner.rollout(model, datas, initial, control)
            times.append(time.perf_counter() - start)
    return float(np.median(times) / (batch * nstep) * 1e6)


def run(args: argparse.Namespace) -> dict:
    config = SceneConfig()
    model, data, scene = _grasped_state(config)
    result = {
        "benchmark": NAME,
        "scene": "two robots, bar held by both grippers after a 0.3 m lift",
        "timestep_s": model.opt.timestep,
        "batch": args.num_envs,
        "nstep": args.nstep,
        "contacts_during_grasp": int(data.ncon),
        "contact_pairs_tested": len(candidate_geom_pairs(model)),
        "contact_pairs_excluded": len(excluded_geom_pairs(model)),
        "contact_pairs_sphere_passed": len(sphere_filtered_pairs(model, data, candidate_geom_pairs(model))),
    }
    for threads in (1, 2):
        per_step = _step_time_us(model, data, args.num_envs, args.nstep, threads, args.repeats)
        result[f"step_us_{threads}_thread"] = per_step
        result[f"steps_per_s_{threads}_thread"] = 1e6 / per_step
    result["reference_step_us_1_thread"] = REFERENCE_STEP_US
    result["reference_steps_per_s_2_threads"] = REFERENCE_STEPS_PER_S_2_THREADS
    result["hold_slip_mm_elliptic_impratio10"] = _hold_slip_mm(config)
    if args.grip_study:
        result["hold_slip_mm_elliptic_impratio1"] = _hold_slip_mm(replace(config, impratio=1.0))
        result["hold_slip_mm_elliptic_condim3"] = _hold_slip_mm(replace(config, object_condim=3))
    return result
