"""Write constraints.txt: the exact versions, in this environment, of every package hybrid_transport needs.

The closure of pyproject.toml's dependencies and of the extras .ci/setup.sh installs, followed through each
installed package's own requirements (their environment markers evaluated here); each package at the version
installed in the running interpreter's environment, as ``name==version``. The project itself is left out, and so is
a local build label (torch's ``+cpu``): ``torch==2.13.0`` takes the CPU build where one lies on disk (pip prefers the
local build of a version) and PyPI's build elsewhere, where ``+cpu`` could not be found.
Run with the environment the tests passed in: ``.venv/bin/python .ci/write_constraints.py``.
"""

from __future__ import annotations

import sys
import tomllib
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parent.parent
#: the extras .ci/setup.sh installs (keep the two lists equal)
EXTRAS = ("dev", "skrl", "sweep", "bench", "docs")


def closure(requirements: list[str]) -> dict[str, str]:
    """``{name: installed version}`` of ``requirements`` and everything they require, markers evaluated here."""
    versions: dict[str, str] = {}
    visited: set[tuple[str, str]] = set()
    # (requirement, the extra of the package that lists it: "" for its base requirements)
    pending = [(Requirement(text), "") for text in requirements]
    while pending:
        requirement, extra = pending.pop()
        if requirement.marker is not None and not requirement.marker.evaluate({"extra": extra}):
            continue
        name = canonicalize_name(requirement.name)
        try:
            distribution = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            sys.exit(f"write_constraints: {name} (required as {requirement}) is not installed here")
        versions[name] = distribution.version
        for wanted in ("", *sorted(requirement.extras)):
            if (name, wanted) not in visited:
                visited.add((name, wanted))
                pending.extend((Requirement(text), wanted) for text in distribution.requires or [])
    return versions


def main() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    requirements = list(project["dependencies"])
    for extra in EXTRAS:
        requirements += project["optional-dependencies"][extra]
    versions = closure(requirements)
    lines = [
        "# The exact versions hybrid_transport is tested with (pyproject.toml holds the compatible ranges): the",
        f"# closure of its dependencies and of the extras {', '.join(EXTRAS)}, as installed in the environment the",
        "# tests passed in. .ci/setup.sh installs with -c constraints.txt; regenerate with",
        "#   .venv/bin/python .ci/write_constraints.py",
        *(f"{name}=={versions[name].partition('+')[0]}" for name in sorted(versions)),
    ]
    (ROOT / "constraints.txt").write_text("\n".join(lines) + "\n")
    print(f"write_constraints: {len(versions)} packages in {ROOT / 'constraints.txt'}")


if __name__ == "__main__":
    main()
