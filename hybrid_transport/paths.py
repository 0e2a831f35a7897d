"""Where the shipped data (``models/``, ``scenarios/``) lives at run time.

Lookup order: the ``HYBRID_TRANSPORT_DATA`` environment variable, the source checkout
(the folder above this package, which an editable install uses), then
``<sys.prefix>/share/hybrid_transport`` where a wheel install puts the data files.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def data_root() -> Path:
    """Return the folder that holds ``models/`` and ``scenarios/``."""
    candidates = []
    if env := os.environ.get("HYBRID_TRANSPORT_DATA"):
        candidates.append(Path(env))
    candidates.append(Path(__file__).resolve().parent.parent)
    candidates.append(Path(sys.prefix) / "share" / "hybrid_transport")
    for root in candidates:
        if (root / "models").is_dir():
            return root
    raise FileNotFoundError(
        "cannot find the hybrid_transport data folder (models/); looked in: "
        + ", ".join(str(c) for c in candidates)
    )


def models_dir() -> Path:
    return data_root() / "models"


def scenarios_dir() -> Path:
    return data_root() / "scenarios"


def robot_mjcf_path() -> Path:
    """The HSR-like robot MJCF: the single kinematic source for MuJoCo and Pinocchio."""
    return models_dir() / "hsr" / "hsr.xml"
