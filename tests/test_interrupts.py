"""Ctrl-C (issue 38, part 5): one line ``interrupted: ...`` and exit status 130 without a traceback, no unfinished
video left, and a training run that writes latest.pt at the end of the iteration the interrupt arrived in."""

from __future__ import annotations

import dataclasses
import os
import signal

import pytest

import hybrid_transport.evaluation.episodes as episodes
from hybrid_transport.cli.main import INTERRUPTED, main
from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.evaluation.video import EpisodeRecorder
from hybrid_transport.paths import scenarios_dir
from learning.ppo.mappo import MAPPOTrainer
from learning.runs.checkpoints import load_checkpoint
from learning.runs.experiment import BudgetSection
from learning.runs.interrupts import deferred_interrupt
from tests.test_episode_video import EPISODE_SECONDS, TINY
from tests.test_input_validation import BASE, write_scenario
from tests.test_stages import EPISODE_STEPS, tiny_experiment


def _interrupted(capsys) -> str:
    captured = capsys.readouterr()
    message = captured.err.strip().splitlines()[-1]
    assert message.startswith("interrupted: stopped by Ctrl-C") and "Traceback" not in captured.err
    return message


def test_ctrl_c_during_a_run_is_one_line_and_exit_130_and_writes_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    scenario = write_scenario(tmp_path / "scenario.toml", BASE)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(episodes, "evaluate", interrupted)
    assert main(["run", str(scenario)]) == INTERRUPTED
    _interrupted(capsys)
    assert list((tmp_path / "results" / "validation").iterdir()) == []  # no results, no lock


def test_ctrl_c_while_a_video_is_recorded_removes_the_unfinished_video(tmp_path, monkeypatch, capsys):
    scenario = tmp_path / "short.toml"
    scenario.write_text(TINY.read_text().replace("episode_seconds = 10.0", f"episode_seconds = {EPISODE_SECONDS}")
                        .replace("num_envs = 4", "num_envs = 2"))
    original = EpisodeRecorder.capture
    frames = []
    folder = tmp_path / "out"

    def capture(self, out):
        frames.append(1)
        if len(frames) == 2:  # two frames into the first episode, its MP4 open
            assert (folder / "random_episode.mp4").is_file()
            raise KeyboardInterrupt
        original(self, out)

    monkeypatch.setattr(EpisodeRecorder, "capture", capture)
    command = ["run", str(scenario), "--controller", "random", "--trials", "2", "--video-episodes", "1",
               "--out", str(folder)]
    assert main(command) == INTERRUPTED
    _interrupted(capsys)
    assert list(folder.iterdir()) == []


def test_the_first_ctrl_c_is_deferred_and_the_second_acts_at_once():
    before = signal.getsignal(signal.SIGINT)  # Python's default, or SIG_IGN in a shell's background job
    with deferred_interrupt() as interrupt:
        os.kill(os.getpid(), signal.SIGINT)
        assert interrupt.requested
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is before  # the handler from before, restored


@pytest.mark.usefixtures("one_torch_thread")
def test_ctrl_c_during_training_writes_latest_pt_after_the_iteration_and_the_rerun_resumes_there(tmp_path,
                                                                                              monkeypatch, capsys):
    from learning.dereco.stages import train

    scenario = load_scenario(scenarios_dir() / "train.toml")
    scenario = scenario.replace(task=dataclasses.replace(scenario.task, episode_seconds=EPISODE_STEPS * 0.05),
                                sim=dataclasses.replace(scenario.sim, num_envs=2))
    experiment = tiny_experiment(budget=BudgetSection(steps=80, num_envs=2, checkpoint_every=100))
    original = MAPPOTrainer.train_iteration

    def train_iteration(self):
        if self.iteration == 1:  # Ctrl-C in the middle of the second iteration
            os.kill(os.getpid(), signal.SIGINT)
        return original(self)

    monkeypatch.setattr(MAPPOTrainer, "train_iteration", train_iteration)
    with pytest.raises(KeyboardInterrupt):
        train(scenario, experiment, tmp_path, method="mappo_wo_pi", seed=0, progress=False)
    assert load_checkpoint(tmp_path / "latest.pt")["iteration"] == 2  # the second iteration finished, then stopped
    assert "finishing this iteration to write latest.pt" in capsys.readouterr().err
    assert not (tmp_path / "policy.pt").exists()
    monkeypatch.undo()

    seen = []

    def record(self):
        seen.append(self.iteration)
        return original(self)

    monkeypatch.setattr(MAPPOTrainer, "train_iteration", record)
    train(scenario, experiment, tmp_path, method="mappo_wo_pi", seed=0, progress=False)
    assert seen[0] == 2 and (tmp_path / "policy.pt").is_file()
