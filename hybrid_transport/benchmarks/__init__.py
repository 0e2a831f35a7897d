"""Benchmarks of the core, run on demand by ``hybrid-transport bench NAME [--json] [options]``.

A benchmark is a module with a docstring (the description of ``hybrid-transport bench NAME --help``),
``add_arguments(parser: argparse.ArgumentParser) -> None`` (its options; ``bench`` adds ``--json``) and
``run(args: argparse.Namespace) -> dict``, the figures it measured, which ``bench`` prints as aligned lines or
as one JSON object (:mod:`hybrid_transport.cli.bench`). Reference figures the project measured on its 2-vCPU
machine kind are reported beside the measured ones as ``reference_*`` keys. A benchmark is found by its name in
the entry-point group ``hybrid_transport.benchmarks`` (protocol: :mod:`hybrid_transport.cli`), where this
package's modules are registered and other packages may register theirs.
"""
