"""The commander: arming, modes, failsafes, land and failure detection."""

from autopilot.commander.commander import Commander

__all__ = ["Commander"]
