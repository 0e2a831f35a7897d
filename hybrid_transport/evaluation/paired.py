r"""Two controllers' outcomes on the same episodes, object by object: who wins where, and whether it is chance.

Evaluation draws every episode's object, mass, friction and table from its seed, environment and episode index
(:mod:`hybrid_transport.evaluation.episodes`), so two results files of one scenario and seed hold the same
episodes, whatever controller ran them. Pairing them removes the spread between episodes from the comparison: of
the :math:`n` episodes both ran, :math:`b` succeeded for A only and :math:`c` for B only, and

.. math::

    \Delta = \hat p_A - \hat p_B = \frac{b - c}{n}, \qquad
    \operatorname{se}(\Delta) = \frac{1}{n}\sqrt{b + c - \frac{(b - c)^2}{n}}

(the paired difference of proportions and its standard error; the interval is :math:`\Delta \pm 1.96\,
\operatorname{se}`, clipped to [-1, 1]). Whether A and B differ at all is McNemar's exact test: under "no
difference" each of the :math:`b + c` discordant episodes is A's with probability 1/2, so

.. math::

    p = \min\Bigl(1,\; 2 \sum_{k=0}^{\min(b, c)} \binom{b + c}{k} 2^{-(b + c)}\Bigr)

(1 when :math:`b = c`). Episodes are matched by (seed, environment, episode index) and must agree on the object,
mass, friction and table height, or the files are refused as not the same episodes.

A results file is what ``run``, ``compare`` and ``evaluate`` write (``results.json``: ``controllers`` ->
name -> ``objects`` -> ``episodes``) or a sweep run's ``sweep_result.json`` (one such block per split).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from hybrid_transport.config.schema import InputError

#: the fields two records of one episode must share
_EPISODE_FIELDS = ("object_name", "mass", "friction", "table_height")


@dataclass(frozen=True)
class PairedObject:
    """One object's paired outcomes (module doc)."""

    object_name: str
    episodes: int
    success_a: float
    success_b: float
    only_a: int
    only_b: int
    difference: float
    interval: tuple[float, float]
    mcnemar_p: float


def mcnemar_exact_p(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value for ``only_a`` and ``only_b`` discordant episodes (module doc)."""
    discordant = only_a + only_b
    if discordant == 0:
        return 1.0
    tail = sum(math.comb(discordant, k) for k in range(min(only_a, only_b) + 1)) / 2.0 ** discordant
    return min(1.0, 2.0 * tail)


def paired_difference(only_a: int, only_b: int, episodes: int,
                      z: float = 1.959964) -> tuple[float, tuple[float, float]]:
    """The paired difference of success rates and its interval (module doc)."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    difference = (only_a - only_b) / episodes
    variance = max(0.0, only_a + only_b - (only_a - only_b) ** 2 / episodes) / episodes ** 2
    half = z * math.sqrt(variance)
    return difference, (max(-1.0, difference - half), min(1.0, difference + half))


def _controllers(data: Any, path: Path) -> dict[str, dict]:
    """name -> {object -> object block} of a results file, the splits of a sweep result merged."""
    if isinstance(data, dict) and isinstance(data.get("controllers"), dict):
        blocks = [data]
    elif isinstance(data, dict) and data and all(isinstance(v, dict) and "controllers" in v for v in data.values()):
        blocks = list(data.values())
    else:
        raise InputError(f"{path}: not a results file (no 'controllers' table, nor splits holding one)")
    merged: dict[str, dict] = {}
    for block in blocks:
        for name, entry in block["controllers"].items():
            objects = entry.get("objects") if isinstance(entry, dict) else None
            if not isinstance(objects, dict):
                raise InputError(f"{path}: controller {name!r} has no 'objects' table")
            merged.setdefault(name, {}).update(objects)
    return merged


def load_outcomes(path: str | Path, controller: str | None = None) -> tuple[str, dict[str, dict[tuple, dict]]]:
    """The controller's name and its episode records, object -> (seed, env, episode) -> record.

    ``path`` is a results file or a folder holding ``results.json`` or ``sweep_result.json``; ``controller`` picks
    one where the file has several (required then)."""
    path = Path(path)
    if path.is_dir():
        found = [path / name for name in ("results.json", "sweep_result.json") if (path / name).is_file()]
        if not found:
            raise InputError(f"{path}: holds neither results.json nor sweep_result.json")
        path = found[0]
    if not path.is_file():
        raise InputError(f"{path}: no such results file")
    try:
        data = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InputError(f"{path}: not a JSON results file ({error})") from None
    controllers = _controllers(data, path)
    if controller is None:
        if len(controllers) != 1:
            raise InputError(f"{path} holds the controllers {', '.join(sorted(controllers))}: name one")
        controller = next(iter(controllers))
    elif controller not in controllers:
        raise InputError(f"{path} has no controller {controller!r}; it holds {', '.join(sorted(controllers))}")
    outcomes: dict[str, dict[tuple, dict]] = {}
    for object_name, block in controllers[controller].items():
        episodes = block.get("episodes") if isinstance(block, dict) else None
        if not isinstance(episodes, list):
            raise InputError(f"{path}: {controller}/{object_name} records no episodes (written before they were kept?)")
        outcomes[object_name] = {(e["seed"], e["env_index"], e["episode_index"]): e for e in episodes}
    return controller, outcomes


def pair_outcomes(a: dict[str, dict[tuple, dict]], b: dict[str, dict[tuple, dict]]) -> list[PairedObject]:
    """Per object both ran, the paired comparison of A against B over the episodes both ran (module doc)."""
    common_objects = [name for name in a if name in b]
    if not common_objects:
        raise InputError(f"the two results share no object (A: {', '.join(a)}; B: {', '.join(b)})")
    rows = []
    for name in common_objects:
        keys = sorted(set(a[name]) & set(b[name]))
        if not keys:
            raise InputError(f"object {name!r}: the two results share no episode (other seeds?)")
        only_a = only_b = wins_a = wins_b = 0
        for key in keys:
            ra, rb = a[name][key], b[name][key]
            for field in _EPISODE_FIELDS:
                if ra.get(field) != rb.get(field):
                    raise InputError(f"object {name!r}, episode {key}: {field} is {ra.get(field)!r} in A and "
                                     f"{rb.get(field)!r} in B: not the same episodes (another scenario?)")
            sa, sb = ra["outcome"] == "success", rb["outcome"] == "success"
            wins_a += sa
            wins_b += sb
            only_a += sa and not sb
            only_b += sb and not sa
        difference, interval = paired_difference(only_a, only_b, len(keys))
        rows.append(PairedObject(name, len(keys), wins_a / len(keys), wins_b / len(keys), only_a, only_b,
                                 difference, interval, mcnemar_exact_p(only_a, only_b)))
    return rows


def as_json(label_a: str, label_b: str, rows: list[PairedObject]) -> dict[str, Any]:
    return {"a": label_a, "b": label_b, "objects": [asdict(row) for row in rows]}


def format_table(label_a: str, label_b: str, rows: list[PairedObject]) -> str:
    """Aligned text: one line per object."""
    header = (f"{'object':<14} {'n':>5} {'A':>6} {'B':>6} {'A only':>7} {'B only':>7} {'A - B':>7} "
              f"{'95% interval':>17} {'McNemar p':>10}")
    lines = [f"A = {label_a}", f"B = {label_b}", header, "-" * len(header)]
    for r in rows:
        lines.append(f"{r.object_name:<14} {r.episodes:>5} {r.success_a:>6.2f} {r.success_b:>6.2f} {r.only_a:>7} "
                     f"{r.only_b:>7} {r.difference:>+7.2f} [{r.interval[0]:+.2f}, {r.interval[1]:+.2f}]"
                     f"{'':>2} {r.mcnemar_p:>10.3g}")
    return "\n".join(lines)
