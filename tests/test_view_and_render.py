"""Watching episodes (issue 34, item 6): the adapters' ``render_mode`` (offscreen frames, the viewer, the libraries'
convention without a mode) and the ``view`` command (its arguments, its refusal without a display, and under
Xvfb, where installed, a live run)."""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from hybrid_transport.cli import view
from hybrid_transport.cli.main import build_parser, main
from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.config.schema import InputError
from hybrid_transport.task.marl_api import AGENTS, RENDER_MODES, parallel_env, vector_env

ROOT = Path(__file__).resolve().parents[1]
QUICKSTART = ROOT / "scenarios/quickstart.toml"
WIDTH, HEIGHT = 160, 120
EPISODE_SECONDS = 0.5  # 10 control steps


@pytest.fixture(scope="module")
def short_scenario():
    scenario = load_scenario(QUICKSTART)
    return scenario.replace(task=dataclasses.replace(scenario.task, episode_seconds=EPISODE_SECONDS),
                            sim=dataclasses.replace(scenario.sim, num_envs=2))


@pytest.fixture
def no_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


def _check_frame(frame: np.ndarray) -> None:
    assert isinstance(frame, np.ndarray) and frame.shape == (HEIGHT, WIDTH, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 10, "the frame is (nearly) one colour"


def _random_actions(env, rng) -> dict[str, np.ndarray]:
    return {agent: rng.uniform(-1, 1, 6).astype(np.float32) for agent in AGENTS}


def test_parallel_env_renders_frames_that_follow_the_episode(short_scenario):
    env = parallel_env(short_scenario, render_mode="rgb_array", width=WIDTH, height=HEIGHT)
    assert env.metadata["render_modes"] == list(RENDER_MODES) and env.render_mode == "rgb_array"
    assert env.metadata["render_fps"] == pytest.approx(1.0 / short_scenario.sim.control_period)
    rng = np.random.default_rng(0)
    env.reset(seed=1)
    first = env.render()
    _check_frame(first)
    np.testing.assert_array_equal(env.render(), first)  # rendering does not change the state
    for _ in range(5):
        env.step(_random_actions(env, rng))
    moved = env.render()
    _check_frame(moved)
    assert np.abs(moved.astype(int) - first).mean() > 0.1, "the frame did not change after 5 steps"
    while env.agents:
        env.step(_random_actions(env, rng))
    last = env.render()  # the finished episode's final state, not the next episode's start
    env.reset()
    assert not np.array_equal(last, env.render())
    env.close()


def test_vector_env_renders_one_frame_per_sub_environment(short_scenario):
    env = vector_env(short_scenario, render_mode="rgb_array", width=WIDTH, height=HEIGHT)
    assert env.metadata["render_modes"] == list(RENDER_MODES)
    env.reset(seed=1)
    frames = env.render()
    assert isinstance(frames, tuple) and len(frames) == env.num_envs == 4
    for frame in frames:
        _check_frame(frame)
    assert frames[0] is frames[1] and frames[2] is frames[3]  # both robots of an environment share its frame
    assert not np.array_equal(frames[0], frames[2]), "two environments' episodes rendered the same"
    rng = np.random.default_rng(0)
    for _ in range(5):
        env.step(rng.uniform(-1, 1, (env.num_envs, 6)))
    assert np.abs(env.render()[0].astype(int) - frames[0]).mean() > 0.1
    env.close()


@pytest.mark.parametrize("make", [parallel_env, vector_env])
def test_an_unknown_render_mode_is_refused(short_scenario, make):
    with pytest.raises(ValueError, match=r"render_mode = 'rgb' is not a render mode: allowed None, 'human', "):
        make(short_scenario, render_mode="rgb")


@pytest.mark.parametrize("make", [parallel_env, vector_env])
def test_human_mode_without_a_display_is_refused_at_construction(short_scenario, make, no_display):
    with pytest.raises(InputError, match=r"render_mode='human' needs a display \(DISPLAY is not set\)"):
        make(short_scenario, render_mode="human")


@pytest.mark.parametrize("make", [parallel_env, vector_env])
def test_render_without_a_render_mode_warns_and_returns_none(short_scenario, make):
    env = make(short_scenario)
    env.reset(seed=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert env.render() is None
    assert any("without specifying any render mode" in str(w.message) for w in caught)
    env.close()


def test_view_without_a_display_is_refused_in_one_line(capsys, no_display):
    assert main(["view", str(QUICKSTART)]) == 2
    captured = capsys.readouterr()
    message = captured.err.strip()
    assert "\n" not in message and captured.out == ""
    assert message.startswith("error: hybrid-transport view needs a display (DISPLAY is not set)")
    assert "hybrid-transport run SCENARIO --video" in message


def test_view_with_a_display_it_cannot_open_is_refused_in_one_line(capsys, monkeypatch):
    monkeypatch.setenv("DISPLAY", ":4321")  # no X server there
    assert main(["view", str(QUICKSTART)]) == 2
    message = capsys.readouterr().err.strip()
    assert "\n" not in message
    assert message.startswith("error: hybrid-transport view needs a display (GLFW cannot open the display ':4321')")


def test_view_takes_the_scenario_positionally_and_a_controller_or_checkpoint():
    parser = build_parser()
    args = parser.parse_args(["view", "s.toml", "--controller", "mpc", "--trials", "3", "--fast"])
    assert (args.scenario, args.controller, args.checkpoint, args.trials, args.fast) == ("s.toml", "mpc", None, 3,
                                                                                         True)
    args = parser.parse_args(["view", "s.toml", "--checkpoint", "p.pt"])
    assert (args.controller, args.checkpoint, args.trials, args.seed, args.no_safety_filter) == (None, "p.pt", 1,
                                                                                                 None, False)
    for old, new in ((["--scenario", "s.toml"], "positional"), (["s.toml", "--policy", "p.pt"], "--checkpoint"),
                     (["s.toml", "--episodes", "2"], "--trials")):
        with pytest.raises(InputError, match=new):
            parser.parse_args(["view", *old])


@pytest.fixture
def played(monkeypatch):
    """``view``'s run with the viewer replaced: what it would play (scenario, controller, trials, seed, options)."""
    calls = []
    monkeypatch.setattr("hybrid_transport.task.env_rendering.require_display", lambda what: None)

    def fake_play(scenario, name, make, trials, seed, **options):
        calls.append({"scenario": scenario, "name": name, "trials": trials, "seed": seed, **options})
        return trials

    monkeypatch.setattr(view, "_play", fake_play)
    return calls


def test_view_plays_the_scenarios_controller_or_the_checkpoints_policy(played):
    assert main(["view", str(QUICKSTART)]) == 0
    assert main(["view", str(QUICKSTART), "--checkpoint", str(ROOT / "checkpoints/table1/dereco_seed0/policy.pt"),
                 "--no-safety-filter", "--seed", "5", "--trials", "2", "--fast"]) == 0
    first, second = played
    assert first["name"] == "scripted" and first["scenario"].sim.num_envs == 1
    assert (first["seed"], first["trials"], first["safety_filter"], first["real_time"]) == (7, 1, None, True)
    assert second["name"] == "policy"
    assert (second["seed"], second["trials"], second["safety_filter"], second["real_time"]) == (5, 2, False, False)


def test_view_refuses_a_checkpoint_for_another_controller(played, capsys):
    assert main(["view", str(QUICKSTART), "--controller", "scripted", "--checkpoint", "p.pt"]) == 2
    assert "'--checkpoint' is for the 'policy' controller" in capsys.readouterr().err
    assert not played


needs_xvfb = pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="Xvfb is not installed (apt-get install xvfb)")


def _under_xvfb(argv: list[str], tmp_path: Path) -> subprocess.CompletedProcess:
    """``argv`` run under a fresh virtual X display (MuJoCo's viewer opens its window there)."""
    return subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 1024x768x24", *argv], capture_output=True, text=True,
                          cwd=tmp_path, timeout=300)


@pytest.fixture
def short_scenario_file(tmp_path) -> Path:
    text = QUICKSTART.read_text()
    assert "episode_seconds = 12.0" in text
    path = tmp_path / "short.toml"
    path.write_text(text.replace("episode_seconds = 12.0", f"episode_seconds = {EPISODE_SECONDS}"))
    return path


@needs_xvfb
def test_view_plays_episodes_in_the_viewer_under_xvfb(short_scenario_file, tmp_path):
    done = _under_xvfb([sys.executable, "-m", "hybrid_transport.cli", "view", str(short_scenario_file),
                        "--controller", "scripted", "--trials", "2", "--fast"], tmp_path)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert [line.split(":")[0] for line in lines] == ["episode 1/2", "episode 2/2"], done.stdout
    assert all("m from the goal" in line for line in lines)


@needs_xvfb
def test_human_render_mode_shows_steps_in_the_viewer_under_xvfb(short_scenario_file, tmp_path):
    code = ("import numpy as np; from hybrid_transport.task.marl_api import parallel_env\n"
            f"env = parallel_env({str(short_scenario_file)!r}, render_mode='human')\n"
            "env.reset(seed=0)\n"
            "while env.agents:\n"
            "    assert env.render() is None\n"
            "    env.step({a: np.zeros(6) for a in env.possible_agents})\n"
            "env.close(); print('closed')")
    done = _under_xvfb([sys.executable, "-c", code], tmp_path)
    assert done.returncode == 0 and done.stdout.strip() == "closed", done.stderr
