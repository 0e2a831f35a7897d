"""The learning side's commands of the ``hybrid-transport`` command line: one module per command (protocol:
:mod:`hybrid_transport.cli`), registered under the entry-point group ``hybrid_transport.commands``."""
