"""MAV_FRAME altitudes into the estimator's AMSL altitude (for commands and global setpoints)."""

from __future__ import annotations

from trisitl_foundation.mavlink_io import mavlink

ABSOLUTE = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT)
RELATIVE = (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


def altitude_amsl(z: float, frame: int, home, origin) -> float | None:
    """``z`` in ``frame`` as metres AMSL; None for a frame not supported or, relative to home,
    before there is a home (``home``: NED from ``origin``, the estimator's (lat, lon, alt))."""
    if frame in ABSOLUTE:
        return z
    if frame in RELATIVE:
        if home is None or origin is None:
            return None
        return origin[2] - home[2] + z
    return None
