"""The vehicle's state as MAVLink messages: attitude, local and global position, GPS, home, the outputs, VFR_HUD,
the position and attitude targets and the paper's controller internals (DEBUG_VECT, NAMED_VALUE_FLOAT); one builder
per message, read from the flight stack (:class:`autopilot.mavlink.telemetry.Telemetry` streams them)."""

from __future__ import annotations

import math

from trisitl_foundation.geodesy import ned_to_geodetic
from trisitl_foundation.mavlink_io import mavlink
from trisitl_foundation.rotations import euler_from_rot, rot_to_quat

from autopilot.control.controller import AttitudeReference
from autopilot.flight_stack import FlightStack


class StateMessages:
    """The state messages of one vehicle (its flight stack's estimate, reference and controller)."""

    def __init__(self, stack: FlightStack):
        self.stack = stack
        self.fc = stack.commander
        self._debug_next = 0  # which of DEBUG_VECTS the next DEBUG_VECT stream message carries

    @property
    def time_boot_ms(self) -> int:
        return int(self.fc.time * 1000) & 0xFFFFFFFF

    def builders(self) -> dict:
        """The streamed ones by message name."""
        return {
            "ATTITUDE": self.attitude,
            "ATTITUDE_QUATERNION": self.attitude_quaternion,
            "LOCAL_POSITION_NED": self.local_position_ned,
            "GLOBAL_POSITION_INT": self.global_position_int,
            "GPS_RAW_INT": self.gps_raw_int,
            "HOME_POSITION": self.home_position,
            "SERVO_OUTPUT_RAW": self.servo_output_raw,
            "POSITION_TARGET_LOCAL_NED": self.position_target_local_ned,
            "ATTITUDE_TARGET": self.attitude_target,
            "VFR_HUD": self.vfr_hud,
            "DEBUG_VECT": self.debug_vect,
        }

    def attitude(self):
        e = self.fc.estimate
        if e is None:
            return None
        r, p, y = euler_from_rot(e.R)
        w = e.angular_velocity
        return mavlink.MAVLink_attitude_message(self.time_boot_ms, r, p, y, w[0], w[1], w[2])

    def attitude_quaternion(self):
        e = self.fc.estimate
        if e is None:
            return None
        q, w = e.quaternion, e.angular_velocity
        return mavlink.MAVLink_attitude_quaternion_message(
            self.time_boot_ms, q[0], q[1], q[2], q[3], w[0], w[1], w[2], [0.0, 0.0, 0.0, 0.0]
        )

    def local_position_ned(self):
        e = self.fc.estimate
        if e is None:
            return None
        p, v = e.position, e.velocity
        return mavlink.MAVLink_local_position_ned_message(self.time_boot_ms, p[0], p[1], p[2], v[0], v[1], v[2])

    def global_position_int(self):
        fc = self.fc
        e = fc.estimate
        if e is None:
            return None
        rel = -(e.position[2] - fc.home[2]) if fc.home is not None else 0.0
        yaw = euler_from_rot(e.R)[2]
        hdg = int(round(math.degrees(yaw) * 100.0)) % 36000
        v = e.velocity
        return mavlink.MAVLink_global_position_int_message(
            self.time_boot_ms,
            int(round(e.lat * 1e7)),
            int(round(e.lon * 1e7)),
            int(round(e.alt * 1000)),
            int(round(rel * 1000)),
            _cm(v[0]),
            _cm(v[1]),
            _cm(v[2]),
            hdg,
        )

    def gps_raw_int(self):
        g = self.stack.gps
        if g is None:
            return None
        # the extensions: alt_ellipsoid (the model's altitudes are ellipsoidal: trisitl_foundation/geodesy.py),
        # h_acc / v_acc in mm from the fix's eph / epv (cm, PX4's reading of HIL_GPS); HIL_GPS carries no speed
        # or heading accuracy, and no GPS yaw: 0, unknown
        h_acc = g.eph * 10 if g.eph != 65535 else 0
        v_acc = g.epv * 10 if g.epv != 65535 else 0
        return mavlink.MAVLink_gps_raw_int_message(
            g.time_usec,
            g.fix_type,
            g.lat,
            g.lon,
            g.alt,
            g.eph,
            g.epv,
            g.vel,
            g.cog,
            g.satellites_visible,
            g.alt,
            h_acc,
            v_acc,
        )

    def home_position(self):
        fc = self.fc
        if fc.home is None or fc.origin is None:
            return None
        h = fc.home
        lat, lon, alt = ned_to_geodetic(fc.origin, *h)
        c, s = math.cos(fc.home_yaw / 2), math.sin(fc.home_yaw / 2)
        return mavlink.MAVLink_home_position_message(
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round(alt * 1000)),
            h[0],
            h[1],
            h[2],
            [c, 0.0, 0.0, s],
            0.0,
            0.0,
            0.0,
            int(fc.time * 1e6),
        )

    def servo_output_raw(self):
        """SERVO_OUTPUT_RAW port 0: the PWM of outputs 1..8 (after motor and servo failures), as PX4's
        actuator outputs (autopilot/control/outputs.py)."""
        pwm = self.stack.output_pwm()
        return mavlink.MAVLink_servo_output_raw_message(int(self.fc.time * 1e6) & 0xFFFFFFFF, 0, *pwm[:8])

    def position_target_local_ned(self):
        ref = self.fc.reference
        if ref is None or isinstance(ref, AttitudeReference):  # an attitude setpoint has no position target
            return None
        p, v, a = ref.position, ref.velocity, ref.acceleration
        ignore_yaw_rate = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        return mavlink.MAVLink_position_target_local_ned_message(
            self.time_boot_ms,
            mavlink.MAV_FRAME_LOCAL_NED,
            ignore_yaw_rate,
            p[0],
            p[1],
            p[2],
            v[0],
            v[1],
            v[2],
            a[0],
            a[1],
            a[2],
            ref.yaw,
            0.0,
        )

    def attitude_target(self):
        """ATTITUDE_TARGET: what the attitude controller flew at its last step (PX4 streams its
        attitude and rate setpoints): ``R_d`` as a quaternion, ``Omega_d`` (rad/s, the desired body
        frame; the body-rate setpoint in rate offboard, the feedforward otherwise) and the
        collective thrust normalised to the maximum collective thrust, as SET_ATTITUDE_TARGET's."""
        c = self.stack.control
        if c is None or not self.stack.output.armed:
            return None
        q = rot_to_quat(c.R_d)
        w = c.omega_d
        thrust = c.thrust / self.stack.controller.collective_max
        return mavlink.MAVLink_attitude_target_message(self.time_boot_ms, 0, list(q), w[0], w[1], w[2], thrust)

    def vfr_hud(self):
        fc = self.fc
        e = fc.estimate
        if e is None:
            return None
        v = e.velocity
        gs = math.hypot(v[0], v[1])
        hdg = int(round(math.degrees(euler_from_rot(e.R)[2]))) % 360
        thr = 0
        control = self.stack.control
        if control is not None:
            thr = int(min(100, max(0, round(100 * control.thrust / (3 * self.stack.af.thrust_max)))))
        return mavlink.MAVLink_vfr_hud_message(gs, gs, hdg, thr, e.alt, -v[2])

    def debug_vect(self):
        """The paper's e_x, e_R and chi in turn, one a message, as DEBUG_VECT named E_X, E_R, CHI: streamed
        only to a link that asks with SET_MESSAGE_INTERVAL (the 3-D viewer on the view link, docs/view.md); at
        interval T each one comes every 3 T."""
        c = self.stack.control
        if c is None:
            return None
        name, attr = DEBUG_VECTS[self._debug_next]
        self._debug_next = (self._debug_next + 1) % len(DEBUG_VECTS)
        return mavlink.MAVLink_debug_vect_message(name, int(self.fc.time * 1e6), *getattr(c, attr))

    def controller_internals(self):
        """DEBUG_VECT / NAMED_VALUE_FLOAT for the flight log: e_R, chi, e_x, torque, resolver, tail."""
        c = self.stack.control
        if c is None:
            return []
        ms = self.time_boot_ms
        us = int(self.fc.time * 1e6)
        a = c.allocation
        return [
            mavlink.MAVLink_debug_vect_message(b"E_R", us, *c.e_R),
            mavlink.MAVLink_debug_vect_message(b"CHI", us, *c.chi),
            mavlink.MAVLink_debug_vect_message(b"E_X", us, *c.e_x),
            mavlink.MAVLink_debug_vect_message(b"TAU", us, *c.torque),
            mavlink.MAVLink_debug_vect_message(b"RPM", us, *a.rotor_speeds),
            mavlink.MAVLink_named_value_float_message(ms, b"TAIL", a.servo_angle),
            mavlink.MAVLink_named_value_float_message(ms, b"THRUST", c.thrust),
            mavlink.MAVLink_named_value_float_message(ms, b"NR_ITER", float(a.iterations)),
            mavlink.MAVLink_named_value_float_message(ms, b"RESID", a.residual if math.isfinite(a.residual) else -1.0),
            mavlink.MAVLink_named_value_float_message(
                ms, b"SAT", float(sum(1 << i for i, s in enumerate(a.saturated) if s))
            ),
        ]


DEBUG_VECTS = ((b"E_X", "e_x"), (b"E_R", "e_R"), (b"CHI", "chi"))  # the DEBUG_VECT stream's names, in turn


def _cm(v: float) -> int:
    return int(max(-32768, min(32767, round(v * 100.0))))
