"""Episode probes: one module per ``hybrid-transport probe-*`` command, sharing one loop over controllers and
objects (:mod:`hybrid_transport.probes.episodes`)."""
