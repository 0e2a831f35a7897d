"""The ``hybrid-transport`` command line: commands and benchmarks are modules that packages register by name.

A *command* is a module with

* a docstring: its first line is the command's line in ``hybrid-transport --help``, the whole docstring the
  description that ``hybrid-transport NAME --help`` prints, line breaks kept and Sphinx markup stripped
  (:func:`~hybrid_transport.cli.options.plain_text`; every option's default is shown,
  :class:`~hybrid_transport.cli.options.HelpFormatter`);
* ``EXAMPLE``: one example command line (a string), the help's epilog;
* ``add_arguments(parser: argparse.ArgumentParser) -> None``: declares the command's arguments;
* ``run(args: argparse.Namespace) -> int``: runs the command on the parsed arguments and returns its exit status.

One grammar holds for every command (:mod:`hybrid_transport.cli.options` declares its options once): a scenario
the command needs is the positional ``SCENARIO`` (an optional one is ``--scenario``), a policy is ``--checkpoint
PATH``, an episode count ``--trials N``, a count of parallel environments ``--num-envs N``; ``--out DIR`` is the
folder the command writes its results into (never empty; where a command needs one and none is given, a fresh
``runs/COMMAND-SCENARIO``); ``--json`` prints the result as one JSON object and ``--no-progress`` hides the progress
bars. An old spelling (``--policy``, ``--episodes``, ``--envs``, ``--batch``, ``--scenario`` where the scenario is
positional, a positional checkpoint) is refused naming the new one, and contradictory options are argparse
mutually exclusive groups.

A *benchmark* is a module of the same shape (its docstring the description of ``hybrid-transport bench NAME
--help``) whose ``run`` returns a dict of figures instead: ``hybrid-transport bench NAME [--json] [options]``
(:mod:`hybrid_transport.cli.bench`) adds ``--json`` to the benchmark's own arguments and prints the dict as one
JSON object, or as aligned ``key: value`` lines.

Registration is by Python entry points: a package names its command modules in the group
``hybrid_transport.commands`` and its benchmark modules in ``hybrid_transport.benchmarks``, the entry point's
name being the command's (or benchmark's) name, e.g. in its ``pyproject.toml``::

    [project.entry-points."hybrid_transport.commands"]
    probe-grasp = "hybrid_transport.cli.probe_grasp"

    [project.entry-points."hybrid_transport.benchmarks"]
    physics = "hybrid_transport.benchmarks.physics"

:func:`hybrid_transport.cli.main.build_parser` finds the commands with :func:`importlib.metadata.entry_points`
(sorted by name; two packages registering the same name are refused) and imports every command module to build
the parser, so a command module imports at its top only what declaring its arguments needs (the standard library,
:mod:`hybrid_transport.cli.options`) and everything else (the scenario loader, torch, MuJoCo, Pinocchio, Ray,
matplotlib) inside ``run``: every ``--help`` then takes a fifth of a second (``hybrid-transport bench cli``);
``bench`` imports only the benchmark asked for. The entry points are the installed package's metadata: after
editing them, reinstall (``pip install -e .``). A command refuses a bad input by raising
:class:`~hybrid_transport.config.schema.InputError`, which :func:`~hybrid_transport.cli.main.main` prints as one
line on stderr, with exit status 2; argparse's own refusals take the same path
(:class:`~hybrid_transport.cli.options.OneLineParser`), and an option's allowed range is declared with its type
(:func:`~hybrid_transport.cli.options.int_in`, :func:`~hybrid_transport.cli.options.float_in`). The command
line is ``hybrid-transport`` (the console script) or ``python -m hybrid_transport.cli``.
"""
