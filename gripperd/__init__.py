"""gripperd: sliding-mode simplex controller of an underwater three-fingered gripper."""

# hal first: it decides, before any module loads, whether the compiled hot path runs.
import hal as _hal  # noqa: F401

__version__ = "0.1.0"
