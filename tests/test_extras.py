"""Extras: a command whose optional package is missing says in one line which extra to install."""

from __future__ import annotations

import importlib
import json
import sys

import pytest

from hybrid_transport.config.schema import InputError
from hybrid_transport.extras import MissingExtra, require


def test_an_installed_package_is_imported():
    assert require("json", "none", "a command") is json


def test_a_missing_package_names_the_extra_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import of ray fails as if it were not installed
    with pytest.raises(MissingExtra) as error:
        require("ray", "sweep", "sweep")
    assert str(error.value) == "sweep needs ray: pip install 'hybrid_transport[sweep]'"
    assert isinstance(error.value, InputError)  # the command line's one line and exit status 2


def test_a_sweep_without_ray_is_refused_before_any_cell_runs(monkeypatch):
    from learning.experiments.sweep import run_sweep

    monkeypatch.setitem(sys.modules, "ray", None)
    ran = []
    with pytest.raises(MissingExtra, match=r"^sweep needs ray: pip install 'hybrid_transport\[sweep\]'$"):
        run_sweep([], lambda *args: ran.append(args))
    assert ran == []


def test_the_ik_benchmark_without_mink_names_the_bench_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "mink", None)
    monkeypatch.delitem(sys.modules, "hybrid_transport.benchmarks.ik", raising=False)
    with pytest.raises(MissingExtra, match=r"^bench ik needs mink: pip install 'hybrid_transport\[bench\]'$"):
        importlib.import_module("hybrid_transport.benchmarks.ik")
