"""Controllers by name, as scenario files and the CLI refer to them.

``scripted``
    the grasp-and-carry plan tracked by the whole-body differential-IK QP (:mod:`controllers.scripted`);
``mpc``
    the same plan tracked by a CasADi model-predictive controller (:mod:`controllers.mpc`);
``oracle``
    the scripted controller told each episode's object (grasp points, mass, friction): the object-aware
    reference (:mod:`controllers.oracle`);
``adaptive``
    the scripted plan with a probe-and-regrasp rule on each robot's own observation: reopens and moves its grasp
    point inward after closing on air, outward after landing on a top face, squeezes harder after a slip
    (:mod:`controllers.adaptive`);
``estimated``
    the oracle's plan on a learned estimate of the object from each robot's own observation history, re-planning
    the grasp when the estimate moves after contact (:mod:`controllers.estimated`); option ``checkpoint`` names the
    estimator (default: the shipped ``checkpoints/estimated/estimator.pt``, :mod:`learning.estimator.controller`);
``random``
    smoothed uniform random actions;
``policy``
    a trained policy; option ``checkpoint`` names its file (:mod:`learning.policy_controller`).

Every controller class declares its options as a frozen dataclass, its ``Options`` (``ScriptedOptions``,
``MPCOptions``, ...: types, defaults and allowed values, see :mod:`hybrid_transport.config.schema`), and
builds itself with ``from_scenario(scenario, options)``. The scenario's ``[controller] options`` and
``options_for`` tables are checked against them before anything runs (:func:`check_controller_section`);
a new controller is one line in :data:`CONTROLLERS`. An option naming a file (``file_path`` metadata, the policy's
``checkpoint``) is taken, when the scenario gives it relative, from the scenario file's folder
(:func:`scenario_options`); options a caller gives (the command line's) are paths as given, from the working
directory.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from controllers.base import Controller
from hybrid_transport.config.scenario import ControllerSection, Scenario
from hybrid_transport.config.schema import InputError, ScenarioError, parse_table, resolve_file_paths

#: controller name -> ``module:class``; a module is imported only when its controller is asked for
CONTROLLERS = {
    "scripted": "controllers.scripted:ScriptedController",
    "oracle": "controllers.oracle:OracleController",
    "adaptive": "controllers.adaptive:AdaptiveController",
    "estimated": "learning.estimator.controller:LearnedEstimatedController",
    "mpc": "controllers.mpc:MPCController",
    "random": "controllers.random_policy:RandomController",
    "policy": "learning.policy_controller:PolicyController",
}


def controller_class(name: str, key: str = "controller.name") -> type:
    """The class of controller ``name``; ScenarioError naming ``key`` if there is none."""
    if name not in CONTROLLERS:
        raise ScenarioError(f"scenario key '{key}' = {name!r} is not a controller: allowed {', '.join(CONTROLLERS)}")
    module, class_name = CONTROLLERS[name].split(":")
    return getattr(importlib.import_module(module), class_name)


def check_options(name: str, options: dict, key: str) -> Any:
    """``options`` of controller ``name`` as its validated ``Options``; ScenarioError naming the key path."""
    return parse_table(controller_class(name, key).Options, options, key)


def check_controller_section(section: ControllerSection) -> None:
    """The scenario's controller name and options, and every ``options_for`` entry's name and options."""
    controller_class(section.name)
    check_options(section.name, section.options, "controller.options")
    for name, options in section.options_for.items():
        key = f"controller.options_for.{name}"
        controller_class(name, key)
        check_options(name, options, key)


def scenario_options(scenario: Scenario, name: str) -> dict:
    """The options ``scenario`` gives controller ``name`` (:meth:`ControllerSection.options_of`), checked, with
    each file path taken from the scenario file's folder when relative; ScenarioError naming the key, its value and
    the resolved path when the file is missing."""
    key = scenario.controller.options_key(name)
    options = scenario.controller.options_of(name)
    check_options(name, options, key)
    return resolve_file_paths(controller_class(name, key).Options, options, scenario.folder, key)


def controller_factory(name: str, scenario: Scenario, options: dict | None = None) -> Callable[[], Controller]:
    """A zero-argument constructor of a fresh controller ``name`` for ``scenario``.

    ``options`` default to the scenario's for ``name`` (:func:`scenario_options`); given ones are taken as they
    are (a relative path from the working directory). The controller
    is built once here, so that an unknown name, a bad option or a missing or mismatched checkpoint raises
    :class:`InputError` before anything runs.
    """
    key = scenario.controller.options_key(name)
    cls = controller_class(name, "controller")
    parsed = check_options(name, scenario_options(scenario, name) if options is None else options, key)
    make = lambda: cls.from_scenario(scenario, parsed)  # noqa: E731
    try:
        make()
    except (ValueError, OSError, RuntimeError) as error:
        raise InputError(f"controller {name!r} ({key}): {error}") from error
    return make
