"""Offboard setpoints off the wire: SET_POSITION_TARGET_LOCAL_NED and _GLOBAL_INT,
SET_ATTITUDE_TARGET.

The type_mask is split into what the setpoint sets (position, velocity,
acceleration, yaw, yaw rate; a field whose ignore bits are all set is None)
and handed to :meth:`Commander.offboard_setpoint`; SET_ATTITUDE_TARGET's as
PX4 reads it (attitude unless bit 7; body rates unless bit 0 or 1, the yaw
rate unless bit 2; thrust unless bit 6; bit 5: thrust_body, of which a
multicopter flies -z) to :meth:`Commander.offboard_attitude`. A refused setpoint is
reported to its sender, at most once a second: a 20 Hz stream of bad
setpoints must not flood the ground station.
"""

from __future__ import annotations

import math

from trisitl_foundation.geodesy import geodetic_to_ned

from autopilot.system.events import WARNING
from autopilot.mavlink.frames import altitude_amsl
from autopilot.mavlink.gcs_links import GcsLinks, Peer
from autopilot.navigator.offboard import SetpointFrame

# SET_POSITION_TARGET_* type_mask bits
TM_POS = 0b111
TM_VEL = 0b111000
TM_ACC = 0b111000000
TM_FORCE = 1 << 9
TM_YAW = 1 << 10
TM_YAW_RATE = 1 << 11
# SET_ATTITUDE_TARGET type_mask bits (ATTITUDE_TARGET_TYPEMASK_*)
ATT_ROLL_RATE = 1
ATT_PITCH_RATE = 2
ATT_YAW_RATE = 4
ATT_THRUST_BODY = 32
ATT_THRUST = 64
ATT_ATTITUDE = 128
SUPPORTED_FRAMES = {f.value: f for f in SetpointFrame}
REFUSAL_NOTICE_PERIOD = 1.0  # s of the plant's clock between two refusal notices


class NoticeLimiter:
    """At most one notice per ``period`` (s of the plant's clock)."""

    def __init__(self, period: float):
        self.period = period
        self.last = -math.inf

    def allow(self, now: float) -> bool:
        if now - self.last >= self.period:
            self.last = now
            return True
        return False


class OffboardInput:
    def __init__(self, stack, links: GcsLinks):
        self.fc = stack.commander
        self.estimator = stack.estimator
        self.links = links
        self.refusals = NoticeLimiter(REFUSAL_NOTICE_PERIOD)

    def register(self) -> None:
        self.links.route("SET_POSITION_TARGET_LOCAL_NED", self.on_local_ned)
        self.links.route("SET_POSITION_TARGET_GLOBAL_INT", self.on_global_int)
        self.links.route("SET_ATTITUDE_TARGET", self.on_attitude_target)

    def on_local_ned(self, msg, peer: Peer) -> None:
        frame = SUPPORTED_FRAMES.get(msg.coordinate_frame)
        if frame is None:
            self.refused(peer, f"Setpoint frame {msg.coordinate_frame} not supported")
            return
        self.setpoint(
            peer,
            frame,
            msg.type_mask,
            (msg.x, msg.y, msg.z),
            (msg.vx, msg.vy, msg.vz),
            (msg.afx, msg.afy, msg.afz),
            msg.yaw,
            msg.yaw_rate,
        )

    def on_global_int(self, msg, peer: Peer) -> None:
        position = None
        if not msg.type_mask & TM_POS:
            origin = self.estimator.origin
            alt = altitude_amsl(msg.alt, msg.coordinate_frame, self.fc.home, origin)
            if origin is None or alt is None:
                self.refused(peer, f"Global setpoint frame {msg.coordinate_frame} not usable")
                return
            lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
            if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
                self.refused(peer, "Global setpoint out of range")
                return
            position = geodetic_to_ned(origin, lat, lon, alt)
        self.setpoint(
            peer,
            SetpointFrame.LOCAL_NED,
            msg.type_mask | (TM_POS if position is None else 0),
            position or (0.0, 0.0, 0.0),
            (msg.vx, msg.vy, msg.vz),
            (msg.afx, msg.afy, msg.afz),
            msg.yaw,
            msg.yaw_rate,
        )

    def setpoint(self, peer: Peer, frame: SetpointFrame, mask: int, pos, vel, acc, yaw, yaw_rate) -> None:
        if mask & TM_FORCE:
            self.refused(peer, "Force setpoints not supported")
            return
        r = self.fc.nav_commands.offboard_setpoint(
            frame,
            None if mask & TM_POS == TM_POS else pos,
            None if mask & TM_VEL == TM_VEL else vel,
            None if mask & TM_ACC == TM_ACC else acc,
            None if mask & TM_YAW else yaw,
            None if mask & TM_YAW_RATE else yaw_rate,
        )
        if not r.ok:
            self.refused(peer, r.reason)

    def on_attitude_target(self, msg, peer: Peer) -> None:
        """PX4's rules: an attitude unless ATTITUDE_IGNORE; body rates when neither the roll nor
        the pitch rate is ignored (a yaw rate ignored is 0); with both, the attitude is flown and
        the yaw rate is its feedforward. Thrust unless THRUST_IGNORE; THRUST_BODY_SET: the
        multicopter's collective thrust is -thrust_body[2] (refused when this pymavlink dialect
        does not decode thrust_body)."""
        mask = msg.type_mask
        attitude = None if mask & ATT_ATTITUDE else tuple(msg.q)
        rates = None
        if not mask & (ATT_ROLL_RATE | ATT_PITCH_RATE):
            rates = (msg.body_roll_rate, msg.body_pitch_rate, 0.0 if mask & ATT_YAW_RATE else msg.body_yaw_rate)
        yaw_rate = None if mask & ATT_YAW_RATE else msg.body_yaw_rate
        if mask & ATT_THRUST_BODY:
            body = getattr(msg, "thrust_body", None)  # a MAVLink 2 extension the dialect may not decode
            if body is None:
                self.refused(peer, "Attitude setpoint ignored: thrust_body not decoded")
                return
            thrust = max(0.0, -body[2])
        else:
            thrust = None if mask & ATT_THRUST else msg.thrust
        r = self.fc.nav_commands.offboard_attitude(attitude, rates, yaw_rate, thrust)
        if not r.ok:
            self.refused(peer, r.reason)

    def refused(self, peer: Peer, reason: str) -> None:
        if self.refusals.allow(self.fc.time):
            self.links.say_to(peer, WARNING, reason)
