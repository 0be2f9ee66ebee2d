"""The safety supervisor: coils off and a latched fault on any doubt (docs/safety.md)."""
