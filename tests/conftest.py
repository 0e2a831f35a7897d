"""Shared fixtures: the scene is compiled once per test session (it takes ~15 ms, but the catalog is parsed too)."""

from __future__ import annotations

import pytest
import torch

from hybrid_transport.object_catalog import load_catalog
from hybrid_transport.scene import SceneConfig, build_scene


@pytest.fixture(scope="session")
def catalog():
    return load_catalog()


@pytest.fixture(scope="session")
def full_scene(catalog):
    """A scene holding every catalog object (one is active at a time)."""
    return build_scene(SceneConfig(objects=tuple(catalog)), catalog)


@pytest.fixture(scope="module")
def one_torch_thread():
    """Torch on one thread for a module's tests (the train command's setting; MuJoCo takes the other core)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
