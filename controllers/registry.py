"""Controllers by name, as scenario files and the CLI refer to them.

``scripted``
    the grasp-and-carry plan tracked by the whole-body differential-IK QP (:mod:`controllers.scripted`);
``mpc``
    the same plan tracked by a CasADi model-predictive controller (:mod:`controllers.mpc`);
``oracle``
    the scripted controller told each episode's object (grasp points, mass, friction): the object-aware
    reference (:mod:`controllers.oracle`);
``random``
    smoothed uniform random actions;
``policy``
    a trained policy; option ``checkpoint`` names its file (:mod:`learning.policy_controller`).

Options come from the scenario's ``[controller] options`` table and are passed to the constructor.
"""

from __future__ import annotations

from collections.abc import Callable

from controllers.base import Controller
from hybrid_transport.scenario import Scenario

CONTROLLERS = ("scripted", "oracle", "mpc", "random", "policy")


def controller_factory(name: str, scenario: Scenario, options: dict | None = None) -> Callable[[], Controller]:
    """A zero-argument constructor of a fresh controller ``name`` for ``scenario``.

    Raises ValueError for an unknown name or options the controller does not take.
    """
    options = dict(scenario.controller.options if options is None else options)
    dt = scenario.sim.control_period
    if name == "scripted":
        from controllers.scripted import ScriptedController

        make = lambda: ScriptedController(dt, **options)  # noqa: E731
    elif name == "oracle":
        from controllers.oracle import OracleController

        make = lambda: OracleController(dt, **options)  # noqa: E731
    elif name == "mpc":
        from controllers.mpc import MPCController

        make = lambda: MPCController(dt, **options)  # noqa: E731
    elif name == "random":
        from controllers.random_policy import RandomController

        make = lambda: RandomController(**options)  # noqa: E731
    elif name == "policy":
        if "checkpoint" not in options:
            raise ValueError("controller 'policy' needs the option 'checkpoint' (path to a trained policy)")
        from learning.policy_controller import PolicyController

        make = lambda: PolicyController.from_checkpoint(scenario=scenario, **options)  # noqa: E731
    else:
        raise ValueError(f"unknown controller {name!r}; available: {', '.join(CONTROLLERS)}")
    try:
        make()  # construct once now, so bad options fail before anything runs
    except TypeError as error:
        raise ValueError(f"controller {name!r}: bad options {sorted(options)}: {error}") from error
    return make
