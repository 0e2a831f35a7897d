"""Write the scenario-file reference (``docs/scenario-reference.md``) with every controller's options.

``python -m controllers.reference`` writes the page; ``--check`` only compares it with the committed one (exit 1
when it differs). The page itself comes from :func:`hybrid_transport.config.reference.scenario_reference`; this
module lives with the controllers because their option tables sit above the configuration layer (a trained policy's
options reach it by name through :mod:`controllers.registry`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from controllers.registry import CONTROLLERS, controller_class
from hybrid_transport.config.reference import PAGE, scenario_reference


def controller_options() -> dict[str, type]:
    """``{controller name: its options dataclass}``, in the registry's order."""
    return {name: controller_class(name).Options for name in CONTROLLERS}


def reference_page() -> str:
    """The page's Markdown, as it should be committed."""
    return scenario_reference(controller_options())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m controllers.reference", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=None, help=f"where to write the page (default: {PAGE} in the checkout)")
    parser.add_argument("--check", action="store_true", help="compare with the page instead of writing it")
    args = parser.parse_args(argv)
    path = Path(args.out) if args.out else Path(__file__).resolve().parents[1] / PAGE
    text = reference_page()
    if args.check:
        current = path.read_text(encoding="utf-8") if path.is_file() else ""
        if current != text:
            print(f"{path} is stale: run python -m controllers.reference", file=sys.stderr)
            return 1
        print(f"{path} is current")
        return 0
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
