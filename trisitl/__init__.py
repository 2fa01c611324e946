"""trisitl: a PX4-style MAVLink software-in-the-loop autopilot for a single tri-rotor."""

from trisitl_foundation import VERSION as __version__  # noqa: F401
