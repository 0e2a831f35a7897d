"""MuJoCo's log file kept out of the working directory.

On every warning (a singular inertia, a NaN in the state, too many contacts) MuJoCo's default handler prints the
message on stderr *and* appends it to ``MUJOCO_LOG.TXT`` in the process's working directory, so a run leaves that
file in whatever folder it was started from, a checkout included. :func:`keep_log_out_of_working_directory` turns
the file off through MuJoCo's log configuration (``mujoco.MjLogConfig``), keeping the stderr line: a warning is
still seen, and what the environment does about a bad step (its divergence flag, the safe stop) is recorded in
the results. It is a C-level setting, not a Python callback, so MuJoCo's rollout threads never call into Python.
The package calls it on import (:mod:`hybrid_transport`), in every process that uses it: Ray's workers too.
"""

from __future__ import annotations

import mujoco


def keep_log_out_of_working_directory() -> None:
    """Stop MuJoCo writing ``MUJOCO_LOG.TXT``; its warnings still go to stderr."""
    config = mujoco.MjLogConfig.get()
    config.logto_file = False
    config.set()

