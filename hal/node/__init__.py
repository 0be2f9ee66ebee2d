"""``gripperd node``: a software gripper node, on the bus what the gripper's electronics do.

``node`` holds the node (``GripperNode``: the ``sim`` plant behind the CAN protocol,
driven by ``handle(msg, now)`` and ``poll(now)``) and its receive loop ``serve``;
``safety`` holds its state machine and watchdogs (``NodeSafety``).
"""
