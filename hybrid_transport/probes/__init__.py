"""Episode probes: one module per ``hybrid-transport probe-*`` command (whose light command module is
``hybrid_transport.cli.probe_*``), sharing one loop over controllers and objects
(:mod:`hybrid_transport.probes.episodes`)."""
