"""FOLLOW_TARGET off the wire (QGroundControl's and MAVSDK's follow-me) into the commander, in
local NED. A message without the POS capability bit carries no target. Its velocity is used when
finite, as PX4 uses it (its receiver does not read the capability bits: MAVSDK 4 sends its target's
velocity with only the POS bit set, and NaN when it has none), except all zeros without the VEL
bit (the spec's "0 for unknown" is not a velocity)."""

from __future__ import annotations

import math

from trisitl_foundation.geodesy import geodetic_to_ned

from autopilot.mavlink.gcs_links import GcsLinks, Peer

CAP_POS, CAP_VEL = 1 << 0, 1 << 1  # FOLLOW_TARGET.est_capabilities


class FollowTargetInput:
    def __init__(self, stack, links: GcsLinks):
        self.stack = stack
        self.links = links

    def register(self) -> None:
        self.links.route("FOLLOW_TARGET", self.on_follow_target, addressed=False)  # it names no target

    def on_follow_target(self, msg, peer: Peer) -> None:
        origin = self.stack.estimator.origin
        if origin is None or not msg.est_capabilities & CAP_POS:
            return
        lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt
        if not (math.isfinite(alt) and -90 <= lat <= 90 and -180 <= lon <= 180) or (msg.lat == 0 and msg.lon == 0):
            return
        vel = None
        if all(math.isfinite(c) for c in msg.vel) and (msg.est_capabilities & CAP_VEL or any(msg.vel)):
            vel = tuple(msg.vel)
        self.stack.commander.nav_commands.follow_target(geodetic_to_ned(origin, lat, lon, alt), vel)
