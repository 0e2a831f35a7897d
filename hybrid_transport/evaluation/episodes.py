"""Evaluate a controller on a scenario: per-object success, failure types, errors, filter activity.

Protocol: for each object of the scenario, ``trials`` episodes with the mass, friction and table
height randomized over the scenario's ranges. The environments are seeded from
``evaluation.seed`` and the object's index, so two controllers evaluated on the same scenario meet
exactly the same episodes (paired seeds): episode parameters are drawn from per-environment
generators that the controllers never touch, and episodes have a fixed length. Each episode is
identified by (object, ``seed``, ``env_index``, ``episode_index``): the batch seed, the environment of
the batch and its how-manieth episode; the results list every episode's record under the object
(``episodes``), so that two controllers can be compared pair by pair.

A scenario with a procedural family (``[family]``, :mod:`hybrid_transport.sim.object_family`) is evaluated on
its ``objects.names`` and on :data:`FAMILY_OBJECT`, the family itself: episodes that each draw an instance from
its pool, their records carrying the instance's member and parameters (``shape``), their summary the split
``family``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Collection
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from tqdm import tqdm

from hybrid_transport.config.scenario import Scenario
from hybrid_transport.sim.object_catalog import SPLITS
from hybrid_transport.task.env import TransportEnv
from hybrid_transport.task.env_api import EnvOutput
from hybrid_transport.task.rewards import OUTCOMES

FAILURES = OUTCOMES[1:]
#: the name under which evaluation runs and reports a scenario's procedural family
FAMILY_OBJECT = "family"


@dataclass(frozen=True)
class EpisodeRecord:
    object_name: str
    seed: int
    env_index: int
    episode_index: int
    mass: float
    friction: float
    table_height: float
    outcome: str
    final_error_m: float
    interventions: int
    limit_violations: int
    episode_return: float
    #: a family instance's member and parameters (None for a catalog object)
    shape: dict | None = None


class ControllerLike(Protocol):
    """What evaluation needs of a controller (``controllers.base.Controller`` is one)."""

    def reset(self, num_envs: int, mask: np.ndarray | None = None) -> None: ...

    def act(self, obs: np.ndarray) -> np.ndarray: ...


def controller_commands(controller: ControllerLike, out: EnvOutput) -> np.ndarray:
    """The controller's commands for ``out``. A controller that declares ``uses_priv = True`` (a trained policy
    whose actor reads privileged information, e.g. MAPPO w PI) is called as ``act(obs, priv=priv)`` with the
    environment's privileged information (N, 2, P), one row per robot; every other controller as ``act(obs)``. A
    controller that declares ``uses_previous_command = True`` first gets the environment's
    ``info["previous_command"]``; one that declares ``uses_probe_events = True`` first gets
    ``see_probe_events(probes)``, probes (N, 2) the step's ``info["hand_probes_object"]`` of the episodes still
    running (False where ``out`` ended an episode, whose observation already belongs to the next one)."""
    if getattr(controller, "uses_previous_command", False) and "previous_command" in out.info:
        controller.set_previous_command(out.info["previous_command"])
    if getattr(controller, "uses_probe_events", False) and "hand_probes_object" in out.info:
        assert out.done is not None
        controller.see_probe_events(out.info["hand_probes_object"] & ~out.done[:, None])
    if getattr(controller, "uses_priv", False):
        return controller.act(out.obs, priv=out.priv)
    return controller.act(out.obs)


def tell_object_knowledge(controller: ControllerLike, env: TransportEnv, mask: np.ndarray | None) -> None:
    """Tell a controller that declares ``uses_object_knowledge = True`` (the ``oracle``) the new episodes' objects."""
    if getattr(controller, "uses_object_knowledge", False):
        controller.inform(env.object_knowledge(), mask)


def object_scenario(scenario: Scenario, object_name: str, num_envs: int) -> Scenario:
    """``scenario`` with ``object_name`` as its only object (:data:`FAMILY_OBJECT`: every episode a family
    instance) and ``num_envs`` environments."""
    sim = dataclasses.replace(scenario.sim, num_envs=num_envs)
    if object_name == FAMILY_OBJECT:
        if scenario.family.share == 0.0:
            raise ValueError(f"scenario '{scenario.name}' has no object family to evaluate ([family] share = 0)")
        return scenario.replace(family=dataclasses.replace(scenario.family, share=1.0), sim=sim)
    objects = dataclasses.replace(scenario.objects, names=(object_name,))
    return scenario.replace(objects=objects, family=dataclasses.replace(scenario.family, share=0.0), sim=sim)


def evaluation_objects(scenario: Scenario) -> tuple[str, ...]:
    """What :func:`evaluate` runs: the scenario's objects, then its family (module doc)."""
    return scenario.objects.names + ((FAMILY_OBJECT,) if scenario.family.share > 0.0 else ())


def object_split(scenario: Scenario, name: str) -> str:
    """The split an evaluated object reports under (the family's is ``family``)."""
    return FAMILY_OBJECT if name == FAMILY_OBJECT else scenario.catalog[name].split


def run_episodes(
    scenario: Scenario,
    make_controller: Callable[[], ControllerLike],
    object_name: str,
    trials: int,
    seed: int,
    *,
    safety_filter: bool | None = None,
    video_path: Path | None = None,
    video_episodes: int = 1,
    video_select: Collection[tuple[int, int]] | None = None,
    video_label: str = "",
    progress: tqdm | None = None,
    observe: Callable[[EnvOutput], None] | None = None,
) -> tuple[list[EpisodeRecord], list[Path]]:
    """Run ``trials`` episodes of one object; returns their records and the videos written: with ``video_path``,
    the first ``video_episodes`` episodes, or those of ``video_select`` (pairs of a record's ``env_index`` and
    ``episode_index``), annotated with ``video_label`` (the controller), see
    :mod:`hybrid_transport.evaluation.video`. ``observe``, when given, is called with the reset's output and then
    with every step's (e.g. :mod:`hybrid_transport.probes.grasp`)."""
    num_envs = max(1, min(scenario.sim.num_envs, trials))
    env = TransportEnv(object_scenario(scenario, object_name, num_envs), safety_filter=safety_filter)
    controller = make_controller()
    records: list[EpisodeRecord] = []
    video = None
    if video_path is not None:
        from hybrid_transport.evaluation.video import EpisodeRecorder  # rendering only when asked for

        video = EpisodeRecorder(env, video_path, video_episodes, select=video_select, label=video_label)
    completed = False
    try:
        out = env.reset(seed=seed)
        controller.reset(num_envs)
        tell_object_knowledge(controller, env, None)
        if observe is not None:
            observe(out)
        params = list(env.episode_params)
        episode_index = np.zeros(num_envs, dtype=np.int64)
        if video is not None:
            video.start()
        while len(records) < trials:
            out = env.step(controller_commands(controller, out))
            if observe is not None:
                observe(out)
            if video is not None:
                video.capture(out)
            if out.done.any():
                for k in np.flatnonzero(out.done):
                    p = params[k]
                    records.append(
                        EpisodeRecord(
                            object_name=object_name,
                            seed=seed,
                            env_index=int(k),
                            episode_index=int(episode_index[k]),
                            mass=p.mass,
                            friction=p.friction,
                            table_height=p.table_height,
                            outcome=OUTCOMES[int(out.info["outcome"][k])],
                            final_error_m=float(out.info["goal_distance"][k]),
                            interventions=int(out.info["episode_interventions"][k]),
                            limit_violations=int(out.info["episode_limit_violations"][k]),
                            episode_return=float(out.info["episode_return"][k].mean()),
                            shape=(None if p.instance is None
                                   else {"member": p.instance.member, **p.instance.params}),
                        )
                    )
                    params[k] = env.episode_params[k]
                    episode_index[k] += 1
                    if progress is not None and len(records) <= trials:
                        progress.update(1)
                controller.reset(num_envs, out.done)
                tell_object_knowledge(controller, env, out.done)
        completed = True
    finally:
        videos = []
        if video is not None and completed:
            videos = video.finish()
        elif video is not None:  # interrupted (Ctrl-C) or failed: no unfinished MP4 left behind
            video.abort()
        env.close()
    return records[:trials], videos


def summarize(records: list[EpisodeRecord], split: str) -> dict:
    """Per-object summary in the JSON shape of ``run`` and ``compare``: success and failure rates, the final
    object-goal distance's mean ``final_error_m`` and standard deviation ``final_error_std_m`` over the trials
    (``sqrt(mean((e - mean e)^2))``; the paper's Table II reports both per object), filter and limit counts."""
    n = len(records)
    outcomes = [r.outcome for r in records]
    errors = np.array([r.final_error_m for r in records])
    return {
        "split": split,
        "trials": n,
        "successes": outcomes.count("success"),
        "success_rate": outcomes.count("success") / n,
        "failures": {name: outcomes.count(name) / n for name in FAILURES},
        "final_error_m": float(errors.mean()),
        "final_error_std_m": float(errors.std()),
        "interventions_per_episode": float(np.mean([r.interventions for r in records])),
        "limit_violations_per_episode": float(np.mean([r.limit_violations for r in records])),
        "mean_return": float(np.mean([r.episode_return for r in records])),
        "episodes": [dataclasses.asdict(r) for r in records],
    }


def evaluate(
    scenario: Scenario,
    make_controller: Callable[[], ControllerLike],
    *,
    trials: int | None = None,
    safety_filter: bool | None = None,
    video_path: Path | None = None,
    video_episodes: int = 1,
    video_failures: bool = False,
    description: str = "evaluate",
    progress: bool = True,
) -> dict:
    """Evaluate over every object of the scenario; returns the per-object summaries and split averages.
    With ``video_path``, the first ``video_episodes`` episodes of the first object are recorded, labelled
    with ``description`` (the controller's name); with ``video_failures`` too, the first ``video_episodes`` failed
    episodes over the objects in order instead (:func:`record_failures`)."""
    trials = trials if trials is not None else scenario.evaluation.trials
    names = evaluation_objects(scenario)
    objects: dict[str, dict] = {}
    played: dict[str, list[EpisodeRecord]] = {}
    with tqdm(total=trials * len(names), desc=description, unit="episode", disable=not progress) as bar:
        for index, name in enumerate(names):
            seed = scenario.evaluation.object_seed(index)
            records, _ = run_episodes(
                scenario,
                make_controller,
                name,
                trials,
                seed,
                safety_filter=safety_filter,
                video_path=video_path if index == 0 and not video_failures else None,
                video_episodes=video_episodes,
                video_label=description,
                progress=bar,
            )
            played[name] = records
            objects[name] = summarize(records, object_split(scenario, name))
    if video_path is not None and video_failures:
        record_failures(scenario, make_controller, played, video_path, video_episodes, safety_filter=safety_filter,
                        label=description)
    result: dict = {"objects": objects}
    for split in (*SPLITS, FAMILY_OBJECT):
        rates = [o["success_rate"] for o in objects.values() if o["split"] == split]
        result[f"{split}_avg"] = float(np.mean(rates)) if rates else None
    result["limit_violations_per_episode"] = float(
        np.mean([o["limit_violations_per_episode"] for o in objects.values()])
    )
    result["interventions_per_episode"] = float(np.mean([o["interventions_per_episode"] for o in objects.values()]))
    return result


def record_failures(scenario: Scenario, make_controller: Callable[[], ControllerLike],
                    played: dict[str, list[EpisodeRecord]], video_path: Path, limit: int, *,
                    safety_filter: bool | None = None, label: str = "") -> list[Path]:
    """Record the first ``limit`` failed episodes of ``played`` (records by object, as :func:`evaluate` ran them)
    by replaying each object's episodes (the same seed, so the same episodes) with those episodes recorded: one
    MP4 per failure, ``STEM_OBJECT_failed.mp4`` beside ``video_path`` (``..._failed_1.mp4``, ... for several of
    one object); returns them. The replay must reproduce the records, else the videos are removed and RuntimeError
    raised (a video would not show the failure)."""
    videos: list[Path] = []
    left = limit
    for index, name in enumerate(evaluation_objects(scenario)):
        failed = [r for r in played.get(name, []) if r.outcome != "success"][:left]
        if not failed:
            continue
        left -= len(failed)
        path = video_path.with_name(f"{video_path.stem}_{name}_failed{video_path.suffix}")
        records, written = run_episodes(scenario, make_controller, name, len(played[name]),
                                        scenario.evaluation.object_seed(index), safety_filter=safety_filter,
                                        video_path=path, video_select={(r.env_index, r.episode_index) for r in failed},
                                        video_label=label)
        if records != played[name]:
            for video in videos + written:
                video.unlink(missing_ok=True)
            raise RuntimeError(f"the replay of {name}'s episodes did not reproduce them: no failure videos written")
        videos += written
        if left == 0:
            break
    return videos


def format_table(results: dict) -> str:
    """A plain-text per-object table of the runs of a results document
    (:mod:`hybrid_transport.evaluation.results_document`), each by its label: successes of trials and the success
    rate, failure rates by type, the final error's mean and standard deviation (m), filter interventions and
    limit violations per episode."""
    lines = []
    header = (
        f"{'controller':<22} {'object':<14} {'succ/n':>9} {'success':>7} {'grasp':>6} {'drop':>6} {'transp':>6} "
        f"{'err[m] mean+-sd':>15} {'interv':>7} {'limviol':>7}"
    )
    lines.append(header)
    lines.append("-" * len(header))
    for result in results["controllers"].values():
        controller = result["label"]
        for name, o in result["objects"].items():
            f = o["failures"]
            count = f"{o['successes']}/{o['trials']}"
            error = f"{o['final_error_m']:.3f} +- {o['final_error_std_m']:.3f}"
            lines.append(
                f"{controller:<22} {name:<14} {count:>9} {o['success_rate']:>7.2f} "
                f"{f['grasp_lift']:>6.2f} {f['drop']:>6.2f} {f['transport']:>6.2f} {error:>15} "
                f"{o['interventions_per_episode']:>7.1f} {o['limit_violations_per_episode']:>7.1f}"
            )
        for split in SPLITS:
            if result.get(f"{split}_avg") is not None:
                lines.append(f"{controller:<22} {split + ' avg':<14} {'':>9} {result[f'{split}_avg']:>7.2f}")
    return "\n".join(lines)

