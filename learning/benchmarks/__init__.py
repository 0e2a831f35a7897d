"""Benchmarks of the learning side, run by ``hybrid-transport bench NAME --json``."""
