"""Hardware abstraction layer: everything about the gripper's hardware, below gripperd.

The types that cross the seam (``hal.types``), the finger's model (``hal.model``), the
backends (``hal.backend``, ``hal.registry``; ``hal.sim``, ``hal.can``), the CAN protocol
and the software node (``hal.can``, ``hal.node``).  Nothing here imports gripperd
(docs/architecture.md).
"""

# First of all: whether the compiled hot path or its sources run (docs/hot-path.md).
from hal import hot_path as hot_path
