"""What gripperd says to the outside: the control protocol and the recording format
(docs/control-protocol.md)."""
