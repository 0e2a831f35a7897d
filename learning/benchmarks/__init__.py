"""Benchmarks of the learning side, run by ``hybrid-transport bench NAME --json`` (protocol:
:mod:`hybrid_transport.benchmarks`), registered under the entry-point group ``hybrid_transport.benchmarks``."""
