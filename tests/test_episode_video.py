"""``run --video-episodes N`` writes N annotated 1280x720 videos, each ending on its held final frame;
``--video-episodes failures[:N]`` records the failed episodes instead."""

from __future__ import annotations

import json
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest

from hybrid_transport.cli.evaluation_options import MAX_VIDEO_EPISODES, VideoChoice, video_choice
from hybrid_transport.cli.main import main
from hybrid_transport.evaluation.video import HOLD_SECONDS

TINY = Path(__file__).parent / "data" / "tiny.toml"
EPISODE_SECONDS = 0.3  # 6 control steps


def test_run_records_the_first_n_episodes(tmp_path, capsys):
    scenario = tmp_path / "short.toml"
    text = TINY.read_text().replace("episode_seconds = 10.0", f"episode_seconds = {EPISODE_SECONDS}")
    scenario.write_text(text.replace("num_envs = 4", "num_envs = 2"))
    out = tmp_path / "out"
    args = ["run", str(scenario), "--controller", "random", "--trials", "2", "--video-episodes", "2", "--out", str(out)]
    assert main([*args, "--json"]) == 0
    json.loads(capsys.readouterr().out)
    videos = sorted(out.glob("*.mp4"))
    assert [v.name for v in videos] == ["random_episode_1.mp4", "random_episode_2.mp4"]
    fps = 20  # 50 ms control period
    for video in videos:
        frames = np.stack(imageio.mimread(video, memtest=False))
        # the first state, the states after the first 5 of the 6 control steps, and the final state held
        steps = round(EPISODE_SECONDS * fps)
        assert frames.shape == (1 + (steps - 1) + round(HOLD_SECONDS * fps), 720, 1280, 3)
        assert frames[0].reshape(-1, 3).std(axis=0).min() > 10
        held = frames[-round(HOLD_SECONDS * fps):, ::4, ::4].astype(np.int16)
        assert np.abs(held - held[-1]).mean() < 1.0, "the final frame is not held"  # up to H.264 noise


@pytest.mark.parametrize("value", ["0", "101", "failures:0", "failed", "failures:x"])
def test_video_episodes_out_of_range_is_refused_before_running(tmp_path, capsys, value):
    out = tmp_path / "out"
    assert main(["run", str(TINY), "--video-episodes", value, "--out", str(out)]) == 2
    assert f"argument --video-episodes: '{value}': allowed " in capsys.readouterr().err
    assert not list(tmp_path.rglob("*.mp4"))


def test_video_choice_reads_a_count_or_the_failures():
    assert video_choice("3") == VideoChoice(3)
    assert video_choice("failures") == VideoChoice(MAX_VIDEO_EPISODES, failures=True)
    assert video_choice("failures:2") == VideoChoice(2, failures=True)


def test_video_episodes_failures_records_the_failed_episodes_of_every_object(tmp_path, capsys):
    """The random controller never lifts the object: every episode fails, so ``failures:3`` records both of the
    first object's episodes and the first of the second's, each ending on its outcome."""
    scenario = tmp_path / "short.toml"
    text = TINY.read_text().replace("episode_seconds = 10.0", f"episode_seconds = {EPISODE_SECONDS}")
    scenario.write_text(text.replace("num_envs = 4", "num_envs = 2"))
    out = tmp_path / "out"
    args = ["run", str(scenario), "--controller", "random", "--trials", "2", "--video-episodes", "failures:3",
            "--out", str(out), "--no-progress", "--json"]
    assert main(args) == 0
    objects = json.loads(capsys.readouterr().out)["controllers"]["random"]["objects"]
    assert [o["successes"] for o in objects.values()] == [0, 0]
    assert sorted(v.name for v in out.glob("*.mp4")) == [
        "random_episode_bar_failed_1.mp4", "random_episode_bar_failed_2.mp4", "random_episode_hexagon_failed.mp4"]
    frames = imageio.mimread(out / "random_episode_hexagon_failed.mp4", memtest=False)
    assert len(frames) == round(EPISODE_SECONDS * 20) + round(HOLD_SECONDS * 20)
