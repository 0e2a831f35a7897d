"""hybrid_transport: DeReCo decentralized cooperative transport with a shared whole-body IK layer."""

__version__ = "0.1.0"
