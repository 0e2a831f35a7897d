"""The scenario-file reference page (docs/scenario-reference.md) is what its generator writes from the schema now.

A new key, a changed default, range or comment changes the generated page; this test then fails until the page is
rewritten with ``python -m controllers.reference``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from controllers.reference import controller_options, reference_page
from hybrid_transport.config.reference import PAGE, field_docs, scenario_reference
from hybrid_transport.config.scenario import _SECTIONS, SimSection

ROOT = Path(__file__).resolve().parents[1]


def test_committed_page_is_current():
    committed = (ROOT / PAGE).read_text(encoding="utf-8")
    assert committed == reference_page(), f"{PAGE} is stale: run python -m controllers.reference"


@pytest.mark.parametrize("section", sorted(_SECTIONS))
def test_every_key_of_every_section_is_on_the_page(section):
    import dataclasses

    page = reference_page()
    for field in dataclasses.fields(_SECTIONS[section]):
        assert f"| `{section}.{field.name}` |" in page


def test_every_controller_has_its_options_table():
    page = reference_page()
    for name, options in controller_options().items():
        assert f"#### `{name}`" in page
        assert options.__dataclass_fields__


def test_field_comments_are_read_from_the_source():
    assert "MuJoCo rollout threads" in field_docs(SimSection)["threads"]


def test_page_does_not_depend_on_the_machine(monkeypatch):
    """sim.threads' default is computed from the CPUs at load time; the page says so instead of printing it."""
    import hybrid_transport.config.scenario as scenario_module

    before = scenario_reference(controller_options())
    monkeypatch.setattr(scenario_module, "cpu_count", lambda: 1)
    assert SimSection().threads == 1
    assert scenario_reference(controller_options()) == before
