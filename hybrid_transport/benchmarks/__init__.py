"""Benchmarks run on demand by ``hybrid-transport bench NAME --json``.

Each module here defines ``NAME: str``, ``add_arguments(parser)`` and ``run(args) -> dict``;
the CLI prints the returned dict as one JSON object. Reference figures measured on the
project's 2-vCPU machine kind (see DESIGN.md) are reported side by side as ``reference_*`` keys.
"""

BENCHMARKS = {
    "physics": "hybrid_transport.benchmarks.physics",
    "ik": "hybrid_transport.benchmarks.ik",
    "env": "hybrid_transport.benchmarks.env",
    "mpc": "hybrid_transport.benchmarks.mpc",
    "train": "learning.benchmarks.train",
    "noise": "hybrid_transport.benchmarks.noise",
    "filter": "hybrid_transport.benchmarks.filter",
    "step_size": "learning.benchmarks.step_size",
    "encoder": "learning.benchmarks.encoder",
}
