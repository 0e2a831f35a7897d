"""The ``hybrid-transport`` command line: one registry of commands, each a module with ``add_arguments`` and ``run``."""
