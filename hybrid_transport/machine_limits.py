"""What this machine can run: the bounds on threads, parallel environments and trials a run may ask for.

The bounds are derived, not guessed:

* threads: at most the CPUs this process may run on (``os.sched_getaffinity``); more threads only contend.
* parallel environments: at most :data:`ENVS_PER_CPU` per CPU (and :data:`MAX_ENVS`). Measured on the 2-core development
  machine (``train`` scenario, safety filter on, zero actions), the batch steps about 5,100 environment-steps per
  second, about 2,500 per core, while one environment holds only 0.14 MB; so time, not memory, is the limit.
  64 environments per core keep one batched control step near 25 ms, half the 50 ms control period;
  the shipped scenarios use at most 32 on 2 cores. 4,096 environments on 2 cores would take 0.8 s a step.
* trials: at most :data:`MAX_TRIALS` episodes per object, a hundred times the paper's protocol (100). At the
  rate above, 10,000 twelve-second episodes of one object are 2.4 M environment-steps, at least 8 minutes
  of bare simulation on 2 cores before any controller's cost; 1,000,000 would be at least 13 hours.
"""

from __future__ import annotations

import os

#: parallel environments allowed per CPU (see the module docstring for the measurement behind it)
ENVS_PER_CPU = 64
#: parallel environments on any machine (the scenario format's cap): 64 per CPU of a 64-core machine
MAX_ENVS = 4096
#: episodes per object a run may ask for (scenario ``evaluation.trials`` and ``--trials``)
MAX_TRIALS = 10_000


def cpu_count() -> int:
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # platforms without affinity masks
        return os.cpu_count() or 1


def max_envs() -> int:
    """Parallel environments this machine can step at a useful rate: :data:`ENVS_PER_CPU` per CPU, at most
    :data:`MAX_ENVS`."""
    return min(ENVS_PER_CPU * cpu_count(), MAX_ENVS)
