"""Experiments over many runs: sweeps on Ray, statistics, Table I and the paper's figures."""
