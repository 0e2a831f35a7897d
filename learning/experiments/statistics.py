r"""Statistics of success rates: over training seeds, and over one evaluation's trials.

Over seeds (:func:`mean_interval`): ``n`` values ``x_1 .. x_n`` (one per seed, or one paired difference per seed)
give the mean with a t confidence interval, :math:`\bar x \pm t_{0.975,\,n-1}\, s / \sqrt{n}`, ``s`` the sample
standard deviation; one value has no interval.

Over trials (:func:`wilson_interval`): one evaluation with ``k`` successes in ``n`` episodes gives the Wilson score
interval :math:`\frac{\hat p + z^2/2n \pm z \sqrt{\hat p (1 - \hat p)/n + z^2/4n^2}}{1 + z^2/n}`, ``z = 1.96``,
which keeps its width at ``k = 0`` and ``k = n`` where the normal approximation collapses.

Table cells: :func:`pm_cell` writes ``mean ± half-width``, :func:`interval_cell` ``mean [lo, hi]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats


def mean_interval(values: Sequence[float], confidence: float = 0.95) -> dict:
    """Mean, sample standard deviation and the half-width of the t confidence interval (None below 2 values)."""
    x = np.asarray(values, dtype=float)
    n = len(x)
    if n == 0:
        raise ValueError("no values to aggregate")
    std = float(x.std(ddof=1)) if n > 1 else None
    half = float(stats.t.ppf(0.5 + confidence / 2, n - 1) * std / math.sqrt(n)) if n > 1 else None
    return {"mean": float(x.mean()), "std": std, "ci95": half, "n": n}


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a success rate ``successes / trials`` (module docstring)."""
    if not 0 <= successes <= trials or trials < 1:
        raise ValueError(f"need 0 <= successes <= trials and trials >= 1, got {successes} of {trials}")
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    return max(0.0, centre - half), min(1.0, centre + half)


def success_rate(successes: int, trials: int) -> dict:
    """``{"mean", "successes", "trials", "ci95": [lo, hi]}``: the rate with its Wilson interval."""
    lo, hi = wilson_interval(successes, trials)
    return {"mean": successes / trials, "successes": successes, "trials": trials, "ci95": [lo, hi]}


def pm_cell(stat: dict | None) -> str:
    """``mean ± half-width`` of a :func:`mean_interval` statistic (``mean`` alone without one, ``-`` for none)."""
    if stat is None:
        return "-"
    if stat["ci95"] is None:
        return f"{stat['mean']:.2f}"
    return f"{stat['mean']:.2f} ± {stat['ci95']:.2f}"


def interval_cell(stat: dict[str, Any] | None) -> str:
    """``mean [lo, hi]`` (or ``mean`` without an interval, ``-`` without a statistic), two decimals."""
    if stat is None:
        return "-"
    if stat["ci95"] is None:
        return f"{stat['mean']:.2f}"
    return f"{stat['mean']:.2f} [{stat['ci95'][0]:.2f}, {stat['ci95'][1]:.2f}]"
