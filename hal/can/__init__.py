"""The CAN link to the gripper's electronics (docs/can-protocol.md).

``protocol`` (identifiers, layouts, enumerations; ``config/gripper.dbc`` for CAN tools),
``codec`` (payloads, sequence counters), ``budget`` (worst-case bus load), ``config``
(the ``hal.can`` section), ``bus`` (opening it); the backend: ``backend`` (the tick
protocol, gripperd's heartbeat), ``watch`` (the node), ``link`` (the frames gripperd
sends), ``counters``, ``error_frames``, ``bus_state`` (the controller's error state).
"""
