"""The samplers of the logged topics (:mod:`autopilot.logger.log_topics` has their formats), pure: each topic's
``D`` message packed straight from one flight stack's objects.

A sampler (:meth:`Samplers.bind`) is a closure with the topic's ``struct`` and message id bound: the values go
from the flight stack's objects straight into the pack, no tuple or dict in between, and what costs (the
estimator's sigmas, a geodetic conversion, the preflight checks) is worked out once per logged time, per change
or per second. The topics come in three groups, as PX4's modules publish them: the vehicle's state, setpoints
and outputs (:class:`StateTopics`), its sensors and estimator (:class:`SensorTopics`), its status
(:class:`StatusTopics`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from math import sqrt

from trisitl_foundation.geodesy import ned_to_geodetic
from trisitl_foundation.hil import FIELDS_BARO, FIELDS_MAG, controls_from_actuators
from trisitl_foundation.rotations import rot_to_quat

from autopilot.control.controller import AttitudeReference
from autopilot.control.outputs import OUTPUT_COUNT
from autopilot.logger.log_topics import NAN, NAV_STATE, SETPOINT_TYPE, TOPICS
from autopilot.system.modes import LandedState

_NONE13 = (0, False, 0, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN)  # position_setpoint: none
_NAN9 = (NAN,) * 9
Sampler = Callable[[int], "bytes | None"]  # a topic's D message at a log time (us), None when there is none


class PositionAccuracy:
    """The estimator's position sigmas (eph, epv), worked out once per logged time for every topic that reads
    them."""

    def __init__(self, stack):
        self.stack = stack
        self._acc_at, self._acc = -1, None

    def at(self, us):
        """(eph, epv) of the estimator's position sigmas, None when it has none; once per logged time.

        With a covariance ``P`` (the EKF's) the square roots of its first three diagonal elements, as
        its ``std()`` has them, read element by element (``std()`` goes through numpy's diag and clip:
        about 10 us a call in flight, against half a microsecond); ``std()`` otherwise."""
        if us != self._acc_at:
            self._acc_at = us
            est = self.stack.estimator
            P = getattr(est, "P", None)
            if P is not None:
                vx, vy, vz = P.item(0, 0), P.item(1, 1), P.item(2, 2)  # sqrt(clip(v, 0)): NaN stays NaN
                x, y = sqrt(0.0 if vx < 0.0 else vx), sqrt(0.0 if vy < 0.0 else vy)
                self._acc = (y if y > x else x, sqrt(0.0 if vz < 0.0 else vz))  # max(x, y)
            else:
                std = est.std()
                if std is None:
                    self._acc = None
                else:
                    x, y = std[0], std[1]
                    self._acc = (float(y if y > x else x), float(std[2]))  # max(x, y)
        return self._acc


class _Topics:
    """What every group reads: the flight stack, its commander, the system id, the clock's epoch (UTC us of
    its 0) and the shared position accuracy."""

    def __init__(self, stack, system_id: int, epoch_us: int, accuracy: PositionAccuracy):
        self.stack = stack
        self.fc = stack.commander
        self.system_id = system_id
        self.epoch_us = epoch_us
        self._accuracy = accuracy.at


class StateTopics(_Topics):
    """The estimate, the setpoints, the actuators and the paper's controller (``tri_controller_status``)."""

    def _vehicle_local_position(self, pack, n, i):
        fc, accuracy = self.fc, self._accuracy

        def take(us):
            e = fc.estimate
            if e is None:
                return None
            p, v, R = e.position, e.velocity, e.R
            origin = fc.origin
            o = origin or (NAN, NAN, NAN)
            eph, epv = accuracy(us) or (0.0, 0.0)
            h = e.horizontal_valid
            g = origin is not None
            # heading: the yaw of euler_from_rot(R)
            return pack(
                n, 68, i, us, us, h, True, h, True, p[0], p[1], p[2], v[0], v[1], v[2],
                math.atan2(R[1][0], R[0][0]), g, g, 0, o[0], o[1], o[2], eph, epv, not h,
            )  # fmt: skip

        return take

    def _vehicle_global_position(self, pack, n, i):
        fc, accuracy = self.fc, self._accuracy

        def take(us):
            e = fc.estimate
            if e is None or fc.origin is None:
                return None
            eph, epv = accuracy(us) or (0.0, 0.0)
            lat, lon, alt = e.geodetic
            return pack(n, 68, i, us, us, lat, lon, alt, alt, eph, epv, not e.horizontal_valid)

        return take

    def _vehicle_attitude(self, pack, n, i):
        fc = self.fc

        def take(us):
            e = fc.estimate
            if e is None:
                return None
            q = e.quaternion
            return pack(n, 68, i, us, us, q[0], q[1], q[2], q[3])

        return take

    def _vehicle_angular_velocity(self, pack, n, i):
        fc = self.fc

        def take(us):
            e = fc.estimate
            if e is None:
                return None
            w = e.angular_velocity
            return pack(n, 68, i, us, us, w[0], w[1], w[2])

        return take

    def _vehicle_attitude_setpoint(self, pack, n, i):
        stack = self.stack

        def take(us):
            c = stack.control
            if c is None:
                return None
            q = rot_to_quat(c.R_d)
            return pack(
                n, 68, i, us, 0.0, q[0], q[1], q[2], q[3], 0.0, 0.0, -c.thrust / stack.controller.collective_max,
                c.integrator_frozen,
            )  # fmt: skip

        return take

    def _vehicle_rates_setpoint(self, pack, n, i):
        stack = self.stack

        def take(us):
            c = stack.control
            if c is None:
                return None
            w = c.omega_d
            return pack(n, 68, i, us, w[0], w[1], w[2], 0.0, 0.0, -c.thrust / stack.controller.collective_max, False)

        return take

    def _vehicle_local_position_setpoint(self, pack, n, i):
        stack, fc = self.stack, self.fc

        def take(us):
            ref, c = fc.reference, stack.control
            if ref is None or c is None or isinstance(ref, AttitudeReference):
                return None
            p, v, a = ref.position, ref.velocity, ref.acceleration
            s = -c.thrust / stack.controller.collective_max
            R = c.R_d
            return pack(
                n, 68, i, us, p[0], p[1], p[2], v[0], v[1], v[2], a[0], a[1], a[2],
                s * R[0][2], s * R[1][2], s * R[2][2], ref.yaw, NAN,
            )  # fmt: skip

        return take

    def _trajectory_setpoint(self, pack, n, i):
        fc = self.fc

        def take(us):
            ref = fc.reference
            if ref is None or isinstance(ref, AttitudeReference):
                return None
            p, v, a = ref.position, ref.velocity, ref.acceleration
            return pack(n, 68, i, us, p[0], p[1], p[2], v[0], v[1], v[2], a[0], a[1], a[2], NAN, NAN, NAN, ref.yaw, NAN)

        return take

    def _position_setpoint_triplet(self, pack, n, i):
        stack, fc = self.stack, self.fc
        params = stack.params
        seen = [None, None]  # (origin, position) and its geodetic position: converted when either changes

        def take(us):
            ref, o = fc.reference, fc.origin
            if ref is None or isinstance(ref, AttitudeReference) or o is None or not fc.armed:
                return None
            p = ref.position
            key = (o, p[0], p[1], p[2])
            if seen[0] != key:
                seen[0], seen[1] = key, ned_to_geodetic(o, *p)
            lat, lon, alt = seen[1]
            v = ref.velocity
            current = (
                us, True, SETPOINT_TYPE.get(fc.mode, 0), v[0], v[1], v[2], lat, lon, alt, ref.yaw, NAN, NAN,
                params["MPC_XY_CRUISE"],
            )  # fmt: skip
            return pack(n, 68, i, us, *_NONE13, *current, *_NONE13)

        return take

    def _actuator_motors(self, pack, n, i):
        stack = self.stack

        def take(us):
            out = stack.delivered
            if not out.armed:
                return pack(n, 68, i, us, us, 0, NAN, NAN, NAN, *_NAN9)
            c = controls_from_actuators(stack.af, out.rotor_speeds, out.servo_angle)
            return pack(n, 68, i, us, us, 0, c[0], c[1], c[2], *_NAN9)

        return take

    def _actuator_servos(self, pack, n, i):
        stack = self.stack

        def take(us):
            out = stack.delivered
            c = controls_from_actuators(stack.af, out.rotor_speeds, out.servo_angle)[3] if out.armed else NAN
            return pack(n, 68, i, us, us, c, NAN, NAN, NAN, NAN, NAN, NAN, NAN)

        return take

    def _actuator_outputs(self, pack, n, i):
        """pwm_out_sim's actuator_outputs: the PWM (us) of PWM_MAIN 1..8 (autopilot/control/outputs.py), 16 slots."""
        stack = self.stack
        spare = (0.0,) * (16 - OUTPUT_COUNT)

        def take(us):
            return pack(n, 68, i, us, OUTPUT_COUNT, *stack.output_pwm(), *spare)

        return take

    def _tri_controller_status(self, pack, n, i):
        stack = self.stack

        def take(us):
            c = stack.control
            if c is None:
                return None
            a = c.allocation
            s = a.saturated
            k = a.iterations
            ex, ev, er, ew, chi, tau, wd, w = c.e_x, c.e_v, c.e_R, c.e_Omega, c.chi, c.torque, c.omega_d, a.rotor_speeds
            return pack(
                n, 68, i, us, ex[0], ex[1], ex[2], ev[0], ev[1], ev[2], er[0], er[1], er[2], ew[0], ew[1], ew[2],
                chi[0], chi[1], chi[2], c.thrust, tau[0], tau[1], tau[2], wd[0], wd[1], wd[2], w[0], w[1], w[2],
                a.servo_angle, k if k < 255 else 255, a.residual,
                (1 if s[0] else 0) | (2 if s[1] else 0) | (4 if s[2] else 0) | (8 if s[3] else 0),
                c.integrator_frozen, c.limited,
            )  # fmt: skip

        return take


class SensorTopics(_Topics):
    """The sensors as the autopilot took them, the battery, the sticks, the estimator's status."""

    def __init__(self, stack, system_id: int, epoch_us: int, accuracy: PositionAccuracy):
        super().__init__(stack, system_id, epoch_us, accuracy)
        self._imu_us = 0

    def _sensor_combined(self, pack, n, i):
        stack = self.stack

        def take(us):
            m = stack.last_sample
            if m is None or not stack.last_fields & 3:  # the IMU's fields
                return None
            t, prev = m.time_usec, self._imu_us  # the previous IMU sample's: the integral dt
            self._imu_us = t
            dt = t - prev if prev else 0  # max(0, min(0xFFFFFFFF, dt)), without the builtins' calls
            dt = (dt if dt <= 0xFFFFFFFF else 0xFFFFFFFF) if dt > 0 else 0
            return pack(n, 68, i, t, m.xgyro, m.ygyro, m.zgyro, dt, 0, m.xacc, m.yacc, m.zacc, dt)

        return take

    def _vehicle_magnetometer(self, pack, n, i):
        stack = self.stack

        def take(us):
            m = stack.last_sample
            if m is None or not stack.last_fields & FIELDS_MAG:
                return None
            return pack(n, 68, i, us, m.time_usec, stack.params.get_int("CAL_MAG0_ID"), m.xmag, m.ymag, m.zmag)

        return take

    def _vehicle_air_data(self, pack, n, i):
        stack = self.stack

        def take(us):
            m = stack.last_sample
            if m is None or not stack.last_fields & FIELDS_BARO:
                return None
            p = m.abs_pressure * 100.0
            rho = p / (287.1 * (m.temperature + 273.15))
            return pack(n, 68, i, us, m.time_usec, 0, m.pressure_alt, p, m.temperature, rho)

        return take

    def _vehicle_gps_position(self, pack, n, i):
        stack, epoch_us = self.stack, self.epoch_us

        def take(us):
            g = stack.gps
            if g is None:
                return None
            return pack(
                n, 68, i, us, g.time_usec, epoch_us + g.time_usec, 0, g.lat * 1e-7, g.lon * 1e-7, g.alt * 1e-3,
                g.alt * 1e-3, g.fix_type, g.eph * 0.01 if g.eph != 65535 else NAN,
                g.epv * 0.01 if g.epv != 65535 else NAN, g.vel * 0.01, g.vn * 0.01, g.ve * 0.01, g.vd * 0.01,
                math.radians(g.cog * 0.01) if g.cog != 65535 else NAN, True, g.satellites_visible,
            )  # fmt: skip

        return take

    def _battery_status(self, pack, n, i):
        fc, params = self.fc, self.stack.params

        def take(us):
            b = fc.battery
            if not b.known:
                return None
            return pack(
                n, 68, i, us, True, b.voltage, b.current, b.consumed, b.remaining, params.get_int("BAT1_N_CELLS"),
                b.warning,
            )  # fmt: skip

        return take

    def _manual_control_setpoint(self, pack, n, i):
        fc = self.fc

        def take(us):
            m = fc.navigator.manual
            if m.time == -math.inf:
                return None
            return pack(n, 68, i, us, int(m.time * 1e6), m.fresh(fc.time, 0.5), 2, m.roll, m.pitch, m.yaw, m.throttle)

        return take

    def _estimator_status(self, pack, n, i):
        stack, fc, accuracy = self.stack, self.fc, self._accuracy

        def take(us):
            est = stack.estimator
            h = est.health(fc.time)
            acc = accuracy(us)
            r = est.test_ratio
            flags = (
                (1 if h.attitude else 0)
                | (6 if h.velocity else 0)
                | (8 if h.position else 0)
                | (16 if h.global_position else 0)
                | (32 if h.attitude and fc.estimate is not None else 0)
            )
            return pack(
                n, 68, i, us, us, acc[0] if acc is not None else NAN, acc[1] if acc is not None else NAN,
                r.get("mag", 0.0), r.get("gps_vel", 0.0), r.get("gps_pos", 0.0), r.get("baro", 0.0), flags,
            )  # fmt: skip

        return take

    def _estimator_innovations(self, pack, n, i):
        stack = self.stack
        none = (NAN, NAN, NAN)

        def take(us):
            inn = stack.estimator.innovation
            if not inn:
                return None
            p = inn.get("gps_pos", none)
            v = inn.get("gps_vel", none)
            m = inn.get("mag", none)
            return pack(
                n, 68, i, us, us, float(v[0]), float(v[1]), float(v[2]), float(p[0]), float(p[1]), float(p[2]),
                float(inn.get("baro", NAN)), float(m[0]), float(m[1]), float(m[2]),
            )  # fmt: skip

        return take


class StatusTopics(_Topics):
    """The vehicle's status, land detector, failsafe flags, home, mission result, commands and parameters."""

    def __init__(self, stack, system_id: int, epoch_us: int, accuracy: PositionAccuracy):
        super().__init__(stack, system_id, epoch_us, accuracy)
        self.armed_time = 0
        self._checks_at, self._checks_ok = -1e9, False  # the preflight checks, looked at once a second

    def _vehicle_status(self, pack, n, i):
        fc, system_id = self.fc, self.system_id

        def take(us):
            if fc.armed and not self.armed_time:
                self.armed_time = us
            elif not fc.armed:
                self.armed_time = 0
            if fc.time - self._checks_at >= 1.0:  # the checks are the costly part: once a second is enough
                self._checks_at, self._checks_ok = fc.time, not fc.preflight_problems()
            return pack(
                n, 68, i, us, self.armed_time, 2 if fc.armed else 1,
                13 if fc.terminated else NAV_STATE.get(fc.mode, 4), 1, 1, fc.failsafe is not None, 15, system_id, 1,
                self._checks_ok,
            )  # fmt: skip

        return take

    def _vehicle_land_detected(self, pack, n, i):
        fc = self.fc

        def take(us):
            s = fc.land_detector.state
            on_ground = s is LandedState.ON_GROUND
            return pack(n, 68, i, us, False, on_ground, on_ground, on_ground, s is LandedState.LANDING)

        return take

    def _failsafe_flags(self, pack, n, i):
        fc = self.fc

        def take(us):
            active = fc.failsafes.active
            e = fc.estimate
            return pack(
                n, 68, i, us, e is None, e is None or not e.horizontal_valid, fc.origin is None or e is None,
                "offboard setpoints lost" in active, fc.home is None, "manual control lost" in active,
                "data link lost" in active, fc.battery.warning, "battery disconnected" in active,
                "geofence breached" in active, "attitude failure" in active, "motor failure" in active,
            )  # fmt: skip

        return take

    def _home_position(self, pack, n, i):
        fc = self.fc
        seen = [None, None]  # (home, origin) and its geodetic position: converted when either changes

        def take(us):
            h, o = fc.home, fc.origin
            if h is None or o is None:
                return None
            if seen[0] != (h, o):
                seen[0], seen[1] = (h, o), ned_to_geodetic(o, *h)
            lat, lon, alt = seen[1]
            return pack(n, 68, i, us, lat, lon, alt, h[0], h[1], h[2], fc.home_yaw, True, True, True)

        return take

    def _mission_result(self, pack, n, i):
        fc = self.fc

        def take(us):
            store = fc.mission.store
            k = len(store.items)
            return pack(n, 68, i, us, -1, store.current, k, k > 0, fc.plans.mission_state() == "complete")

        return take

    def _vehicle_command(self, pack, n, i):
        def take(us, msg=None, source=(0, 0)):
            """A COMMAND_LONG / COMMAND_INT as it arrived (``msg``: its fields, x/y scaled to degrees for INT)."""
            if msg is None:
                return None
            x, y = (msg.x * 1e-7, msg.y * 1e-7) if hasattr(msg, "x") else (msg.param5, msg.param6)
            z = msg.z if hasattr(msg, "z") else msg.param7
            return pack(
                n, 68, i, us, msg.param1, msg.param2, msg.param3, msg.param4, x, y, z, msg.command,
                msg.target_system, msg.target_component, source[0], source[1], True,
            )  # fmt: skip

        return take

    def _parameter_update(self, pack, n, i):
        def take(us):
            return pack(n, 68, i, us, 0)

        return take


class Samplers:
    """The topics' samplers of one flight stack; ``epoch_us``: the UTC time of the clock's 0."""

    def __init__(self, stack, system_id: int, epoch_us: int = 0):
        accuracy = PositionAccuracy(stack)
        self.groups = tuple(g(stack, system_id, epoch_us, accuracy) for g in (StateTopics, SensorTopics, StatusTopics))

    def bind(self, name: str, msg_id: int) -> Sampler:
        """The topic's :data:`Sampler` for its message id."""
        topic = TOPICS[name]
        for group in self.groups:
            make = getattr(group, "_" + name, None)
            if make is not None:
                return make(topic.pack_data, topic.length, msg_id)
        raise KeyError(f"no sampler for the topic {name!r}")
