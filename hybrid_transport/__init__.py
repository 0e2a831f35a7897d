"""hybrid_transport: DeReCo decentralized cooperative transport with a shared whole-body IK layer.

Importing the package selects MuJoCo's OSMesa (CPU) rendering backend unless ``MUJOCO_GL``
is already set: MuJoCo reads the variable when it is first imported, so this must happen
before any ``import mujoco``. Set ``MUJOCO_GL=egl`` to render on a GPU instead. MuJoCo's log file is turned
off as soon as MuJoCo is imported, so that no warning leaves ``MUJOCO_LOG.TXT`` in the working directory
(:mod:`hybrid_transport.mujoco_log`); the package itself does not import MuJoCo.
"""

import os

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

from hybrid_transport.mujoco_log import configure_on_mujoco_import  # noqa: E402 (after MUJOCO_GL)

configure_on_mujoco_import()

__version__ = "0.1.0"
