"""The learning side's commands of the ``hybrid-transport`` command line."""
