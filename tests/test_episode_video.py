"""``run --video-episodes N`` writes N annotated 1280x720 videos, each ending on its held final frame."""

from __future__ import annotations

import json
from pathlib import Path

import imageio.v2 as imageio
import numpy as np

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


def test_video_episodes_out_of_range_is_refused_before_running(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(TINY), "--video-episodes", "0", "--out", str(out)]) == 2
    assert "option '--video-episodes' = 0: allowed [1, 100]" in capsys.readouterr().err
    assert not list(tmp_path.rglob("*.mp4"))
