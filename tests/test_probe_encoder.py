"""`hybrid-transport probe-encoder`: bad run folders are refused naming what is missing (the measurement itself,
:func:`learning.dereco.stage2.student_rollout_losses`, is tested in test_stage2.py)."""

import subprocess
import sys


def _probe(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hybrid_transport.cli", "probe-encoder", *args],
                          capture_output=True, text=True)


def test_a_folder_without_stage2_is_refused_by_name(tmp_path):
    result = _probe("--checkpoint", str(tmp_path))
    assert result.returncode == 2
    assert "no stage2.pt, experiment.toml in it" in result.stderr


def test_a_missing_teacher_is_refused_by_name(tmp_path):
    (tmp_path / "stage2.pt").write_bytes(b"")
    (tmp_path / "experiment.toml").write_text("")
    result = _probe("--checkpoint", str(tmp_path))
    assert result.returncode == 2 and "give one with '--stage1'" in result.stderr
