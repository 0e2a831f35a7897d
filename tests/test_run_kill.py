"""A run killed with SIGKILL in the middle continues from its checkpoint on the next call, then is skipped."""

import os
import signal
import subprocess
import sys
import time

import pytest

from learning.dereco.stages import run_experiment
from learning.runs.checkpoints import load_checkpoint
from learning.runs.experiment import load_experiment
from learning.runs.training_log import column, read_log

ITERATIONS = 40  # of 2 environments x 10 steps: long enough to be killed in the middle

RUN = """
import sys, torch
torch.set_num_threads(1)
from learning.runs.experiment import load_experiment
from learning.dereco.stages import run_experiment
run_experiment(load_experiment(sys.argv[1]), "mappo_wo_pi", 0, sys.argv[2])
"""


def test_sigkill_in_the_middle_then_resume_then_skip(tmp_path, tiny_experiment):
    experiment_file = tiny_experiment("kill", ["mappo_wo_pi"], [0], ITERATIONS)
    out = tmp_path / "runs"
    log = out / "mappo_wo_pi_seed0" / "mappo_log.csv"
    process = subprocess.Popen([sys.executable, "-c", RUN, str(experiment_file), str(out)], cwd=tmp_path)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and process.poll() is None:
            if log.is_file() and len(read_log(log)) >= 3:
                break
            time.sleep(0.05)
        if process.poll() is not None:
            pytest.fail(f"the run ended (status {process.returncode}) before it could be killed")
        os.kill(process.pid, signal.SIGKILL)
        process.wait()
    finally:
        if process.poll() is None:
            process.kill()
    killed_at = len(read_log(log))
    assert 3 <= killed_at < ITERATIONS
    assert not (out / "mappo_wo_pi_seed0" / "policy.pt").exists()
    resumed_from = load_checkpoint(out / "mappo_wo_pi_seed0" / "latest.pt")["iteration"]
    assert resumed_from >= 2

    experiment = load_experiment(experiment_file)
    outcome = run_experiment(experiment, "mappo_wo_pi", 0, out)
    assert outcome.status == "trained"
    assert column(read_log(log), "iteration").tolist() == list(range(1, ITERATIONS + 1))  # each iteration once
    assert load_checkpoint(outcome.policy)["iteration"] == ITERATIONS
    assert run_experiment(experiment, "mappo_wo_pi", 0, out).status == "skipped"
    assert experiment.runs() == [("mappo_wo_pi", 0)]
