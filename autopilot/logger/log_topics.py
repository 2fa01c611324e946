"""PX4's logged topics, as this vehicle has them: formats (PX4's names and types) and samplers, pure.

Each topic is a :class:`trisitl_foundation.ulog.Topic` with the fields of
PX4-Autopilot's ``msg/<Name>.msg`` this vehicle can fill (a subset of each
message, in PX4's order, with PX4's names and types), and a sampler that
reads the flight stack's state (estimate, controller output ``control``,
commander, navigator, last sensor sample and fix) and returns the field
values, or None when the vehicle has nothing to say (no estimate yet, no
controller step). ``tri_controller_status`` is this vehicle's own: the
paper's quantities of the last control step.

When each is logged (``SDLOG_PROFILE`` bits -> intervals, PX4's
``src/modules/logger/logged_topics.cpp``) is :data:`PROFILES`; how often a
topic is looked at is its :data:`SOURCE` (every sample, every control step,
on change, on a new GPS fix). No files, no sockets, no clocks.
"""

from __future__ import annotations

import math

from trisitl_foundation.geodesy import ned_to_geodetic
from trisitl_foundation.hil import FIELDS_BARO, FIELDS_MAG, controls_from_actuators
from trisitl_foundation.rotations import euler_from_rot, rot_to_quat
from trisitl_foundation.ulog import Topic

from autopilot.control.controller import AttitudeReference
from autopilot.system.modes import LandedState, Mode
from autopilot.control.outputs import OUTPUT_COUNT

NAN = math.nan
F3, F4 = "float[3]", "float[4]"

# PX4's vehicle_status.nav_state numbers (msg/VehicleStatus.msg NAVIGATION_STATE_*)
NAV_STATE = {
    Mode.ALTCTL: 1,
    Mode.POSCTL: 2,
    Mode.MISSION: 3,
    Mode.HOLD: 4,
    Mode.RTL: 5,
    Mode.OFFBOARD: 14,
    Mode.TAKEOFF: 17,
    Mode.LAND: 18,
    Mode.FOLLOW: 19,
    Mode.ORBIT: 21,
}
# position_setpoint.type (msg/PositionSetpoint.msg SETPOINT_TYPE_*)
SETPOINT_TYPE = {Mode.TAKEOFF: 3, Mode.LAND: 4, Mode.HOLD: 2, Mode.ORBIT: 2}

_PS = Topic(
    "position_setpoint",
    [
        ("uint64_t", "timestamp"),
        ("bool", "valid"),
        ("uint8_t", "type"),
        ("float", "vx"),
        ("float", "vy"),
        ("float", "vz"),
        ("double", "lat"),
        ("double", "lon"),
        ("float", "alt"),
        ("float", "yaw"),
        ("float", "loiter_radius"),
        ("float", "acceptance_radius"),
        ("float", "cruising_speed"),
    ],
)

TOPICS: dict[str, Topic] = {
    t.name: t
    for t in [
        Topic(
            "vehicle_local_position",
            [
                ("uint64_t", "timestamp"),
                ("uint64_t", "timestamp_sample"),
                ("bool", "xy_valid"),
                ("bool", "z_valid"),
                ("bool", "v_xy_valid"),
                ("bool", "v_z_valid"),
                ("float", "x"),
                ("float", "y"),
                ("float", "z"),
                ("float", "vx"),
                ("float", "vy"),
                ("float", "vz"),
                ("float", "heading"),
                ("bool", "xy_global"),
                ("bool", "z_global"),
                ("uint64_t", "ref_timestamp"),
                ("double", "ref_lat"),
                ("double", "ref_lon"),
                ("float", "ref_alt"),
                ("float", "eph"),
                ("float", "epv"),
                ("bool", "dead_reckoning"),
            ],
        ),
        Topic(
            "vehicle_global_position",
            [
                ("uint64_t", "timestamp"),
                ("uint64_t", "timestamp_sample"),
                ("double", "lat"),
                ("double", "lon"),
                ("float", "alt"),
                ("float", "alt_ellipsoid"),
                ("float", "eph"),
                ("float", "epv"),
                ("bool", "dead_reckoning"),
            ],
        ),
        Topic("vehicle_attitude", [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), (F4, "q")]),
        Topic(
            "vehicle_attitude_setpoint",
            [
                ("uint64_t", "timestamp"),
                ("float", "yaw_sp_move_rate"),
                (F4, "q_d"),
                (F3, "thrust_body"),
                ("bool", "reset_integral"),
            ],
        ),
        Topic(
            "vehicle_rates_setpoint",
            [
                ("uint64_t", "timestamp"),
                ("float", "roll"),
                ("float", "pitch"),
                ("float", "yaw"),
                (F3, "thrust_body"),
                ("bool", "reset_integral"),
            ],
        ),
        Topic("vehicle_angular_velocity", [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), (F3, "xyz")]),
        Topic(
            "vehicle_local_position_setpoint",
            [
                ("uint64_t", "timestamp"),
                ("float", "x"),
                ("float", "y"),
                ("float", "z"),
                ("float", "vx"),
                ("float", "vy"),
                ("float", "vz"),
                (F3, "acceleration"),
                (F3, "thrust"),
                ("float", "yaw"),
                ("float", "yawspeed"),
            ],
        ),
        Topic(
            "trajectory_setpoint",
            [
                ("uint64_t", "timestamp"),
                (F3, "position"),
                (F3, "velocity"),
                (F3, "acceleration"),
                (F3, "jerk"),
                ("float", "yaw"),
                ("float", "yawspeed"),
            ],
        ),
        Topic(
            "position_setpoint_triplet", [("uint64_t", "timestamp"), (_PS, "previous"), (_PS, "current"), (_PS, "next")]
        ),
        Topic(
            "actuator_motors",
            [
                ("uint64_t", "timestamp"),
                ("uint64_t", "timestamp_sample"),
                ("uint16_t", "reversible_flags"),
                ("float[12]", "control"),
            ],
        ),
        Topic(
            "actuator_servos", [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("float[8]", "control")]
        ),
        Topic("actuator_outputs", [("uint64_t", "timestamp"), ("uint32_t", "noutputs"), ("float[16]", "output")]),
        Topic(
            "sensor_combined",
            [
                ("uint64_t", "timestamp"),
                (F3, "gyro_rad"),
                ("uint32_t", "gyro_integral_dt"),
                ("int32_t", "accelerometer_timestamp_relative"),
                (F3, "accelerometer_m_s2"),
                ("uint32_t", "accelerometer_integral_dt"),
            ],
        ),
        Topic(
            "vehicle_gps_position",
            [
                ("uint64_t", "timestamp"),
                ("uint64_t", "timestamp_sample"),
                ("uint64_t", "time_utc_usec"),
                ("uint32_t", "device_id"),
                ("double", "latitude_deg"),
                ("double", "longitude_deg"),
                ("double", "altitude_msl_m"),
                ("double", "altitude_ellipsoid_m"),
                ("uint8_t", "fix_type"),
                ("float", "eph"),
                ("float", "epv"),
                ("float", "vel_m_s"),
                ("float", "vel_n_m_s"),
                ("float", "vel_e_m_s"),
                ("float", "vel_d_m_s"),
                ("float", "cog_rad"),
                ("bool", "vel_ned_valid"),
                ("uint8_t", "satellites_used"),
            ],
        ),
        Topic(
            "vehicle_magnetometer",
            [
                ("uint64_t", "timestamp"),
                ("uint64_t", "timestamp_sample"),
                ("uint32_t", "device_id"),
                (F3, "magnetometer_ga"),
            ],
        ),
        Topic(
            "vehicle_air_data",
            [
                ("uint64_t", "timestamp"),
                ("uint64_t", "timestamp_sample"),
                ("uint32_t", "baro_device_id"),
                ("float", "baro_alt_meter"),
                ("float", "baro_pressure_pa"),
                ("float", "baro_temp_celcius"),
                ("float", "rho"),
            ],
        ),
        Topic(
            "battery_status",
            [
                ("uint64_t", "timestamp"),
                ("bool", "connected"),
                ("float", "voltage_v"),
                ("float", "current_a"),
                ("float", "discharged_mah"),
                ("float", "remaining"),
                ("uint8_t", "cell_count"),
                ("uint8_t", "warning"),
            ],
        ),
        Topic(
            "vehicle_status",
            [
                ("uint64_t", "timestamp"),
                ("uint64_t", "armed_time"),
                ("uint8_t", "arming_state"),
                ("uint8_t", "nav_state"),
                ("uint8_t", "hil_state"),
                ("uint8_t", "vehicle_type"),
                ("bool", "failsafe"),
                ("uint8_t", "system_type"),
                ("uint8_t", "system_id"),
                ("uint8_t", "component_id"),
                ("bool", "pre_flight_checks_pass"),
            ],
        ),
        Topic(
            "vehicle_land_detected",
            [
                ("uint64_t", "timestamp"),
                ("bool", "freefall"),
                ("bool", "ground_contact"),
                ("bool", "maybe_landed"),
                ("bool", "landed"),
                ("bool", "in_descend"),
            ],
        ),
        Topic(
            "failsafe_flags",
            [
                ("uint64_t", "timestamp"),
                ("bool", "attitude_invalid"),
                ("bool", "local_position_invalid"),
                ("bool", "global_position_invalid"),
                ("bool", "offboard_control_signal_lost"),
                ("bool", "home_position_invalid"),
                ("bool", "manual_control_signal_lost"),
                ("bool", "gcs_connection_lost"),
                ("uint8_t", "battery_warning"),
                ("bool", "battery_unhealthy"),
                ("bool", "geofence_breached"),
                ("bool", "fd_critical_failure"),
                ("bool", "fd_motor_failure"),
            ],
        ),
        Topic(
            "home_position",
            [
                ("uint64_t", "timestamp"),
                ("double", "lat"),
                ("double", "lon"),
                ("float", "alt"),
                ("float", "x"),
                ("float", "y"),
                ("float", "z"),
                ("float", "yaw"),
                ("bool", "valid_alt"),
                ("bool", "valid_hpos"),
                ("bool", "valid_lpos"),
            ],
        ),
        Topic(
            "mission_result",
            [
                ("uint64_t", "timestamp"),
                ("int32_t", "seq_reached"),
                ("uint16_t", "seq_current"),
                ("uint16_t", "seq_total"),
                ("bool", "valid"),
                ("bool", "finished"),
            ],
        ),
        Topic(
            "vehicle_command",
            [
                ("uint64_t", "timestamp"),
                ("float", "param1"),
                ("float", "param2"),
                ("float", "param3"),
                ("float", "param4"),
                ("double", "param5"),
                ("double", "param6"),
                ("float", "param7"),
                ("uint32_t", "command"),
                ("uint8_t", "target_system"),
                ("uint8_t", "target_component"),
                ("uint8_t", "source_system"),
                ("uint16_t", "source_component"),
                ("bool", "from_external"),
            ],
        ),
        Topic(
            "manual_control_setpoint",
            [
                ("uint64_t", "timestamp"),
                ("uint64_t", "timestamp_sample"),
                ("bool", "valid"),
                ("uint8_t", "data_source"),
                ("float", "roll"),
                ("float", "pitch"),
                ("float", "yaw"),
                ("float", "throttle"),
            ],
        ),
        Topic(
            "estimator_status",
            [
                ("uint64_t", "timestamp"),
                ("uint64_t", "timestamp_sample"),
                ("float", "pos_horiz_accuracy"),
                ("float", "pos_vert_accuracy"),
                ("float", "hdg_test_ratio"),
                ("float", "vel_test_ratio"),
                ("float", "pos_test_ratio"),
                ("float", "hgt_test_ratio"),
                ("uint16_t", "solution_status_flags"),
            ],
        ),
        Topic(
            "estimator_innovations",
            [
                ("uint64_t", "timestamp"),
                ("uint64_t", "timestamp_sample"),
                ("float[2]", "gps_hvel"),
                ("float", "gps_vvel"),
                ("float[2]", "gps_hpos"),
                ("float", "gps_vpos"),
                ("float", "baro_vpos"),
                (F3, "mag_field"),
            ],
        ),
        Topic("parameter_update", [("uint64_t", "timestamp"), ("uint32_t", "instance")]),
        Topic(
            "tri_controller_status",
            [
                ("uint64_t", "timestamp"),
                (F3, "e_x"),
                (F3, "e_v"),
                (F3, "e_r"),
                (F3, "e_omega"),
                (F3, "chi"),
                ("float", "f"),
                (F3, "tau"),
                (F3, "omega_d"),
                (F3, "rotor_speeds"),
                ("float", "servo_angle"),
                ("uint8_t", "iterations"),
                ("float", "residual"),
                ("uint8_t", "saturated"),
                ("bool", "integrator_frozen"),
                ("bool", "envelope_limited"),
            ],
        ),
    ]
}
NESTED = (_PS,)

# How a topic is looked at: "sample" every HIL_SENSOR, "control" every controller step, "gps" each new fix,
# "change" at 10 Hz and logged when it changed (and once a second), "event" when the shell says so.
SOURCE = {
    name: "control"
    for name in (
        "vehicle_attitude_setpoint",
        "vehicle_rates_setpoint",
        "vehicle_local_position_setpoint",
        "trajectory_setpoint",
        "actuator_motors",
        "actuator_servos",
        "actuator_outputs",
        "tri_controller_status",
    )
}
SOURCE.update(
    {
        name: "sample"
        for name in (
            "vehicle_local_position",
            "vehicle_global_position",
            "vehicle_attitude",
            "vehicle_angular_velocity",
            "sensor_combined",
            "vehicle_magnetometer",
            "vehicle_air_data",
            "battery_status",
            "manual_control_setpoint",
            "estimator_status",
            "estimator_innovations",
            "position_setpoint_triplet",
        )
    }
)
SOURCE.update({"vehicle_gps_position": "gps", "vehicle_command": "event", "parameter_update": "event"})
SOURCE.update(
    {
        name: "change"
        for name in ("vehicle_status", "vehicle_land_detected", "failsafe_flags", "home_position", "mission_result")
    }
)

# SDLOG_PROFILE bit -> {topic: interval ms, 0 every update}: PX4's logged_topics.cpp, for the topics this
# vehicle has (add_default_topics' general intervals, not its SITL-only overrides; a topic added twice keeps
# the later interval, as vehicle_magnetometer's 500 ms after 200)
PROFILES = {
    0: {
        "vehicle_local_position": 100,
        "vehicle_global_position": 200,
        "vehicle_attitude": 50,
        "vehicle_attitude_setpoint": 50,
        "vehicle_rates_setpoint": 20,
        "vehicle_angular_velocity": 20,
        "vehicle_local_position_setpoint": 100,
        "trajectory_setpoint": 200,
        "position_setpoint_triplet": 200,
        "actuator_motors": 100,
        "actuator_servos": 100,
        "actuator_outputs": 100,
        "sensor_combined": 0,
        "vehicle_gps_position": 100,
        "vehicle_magnetometer": 500,
        "vehicle_air_data": 200,
        "battery_status": 200,
        "vehicle_status": 0,
        "vehicle_land_detected": 0,
        "failsafe_flags": 0,
        "home_position": 0,
        "mission_result": 0,
        "vehicle_command": 0,
        "manual_control_setpoint": 200,
        "estimator_status": 200,
        "estimator_innovations": 500,
        "parameter_update": 0,
        "tri_controller_status": 20,
    },
    1: {
        "sensor_combined": 0,
        "vehicle_air_data": 0,
        "vehicle_gps_position": 0,
        "vehicle_land_detected": 0,
        "vehicle_magnetometer": 0,
        "vehicle_status": 0,
    },  # estimator replay
    3: {"sensor_combined": 0, "vehicle_angular_velocity": 0, "actuator_motors": 0},  # system identification
    4: {
        "manual_control_setpoint": 0,
        "sensor_combined": 0,
        "vehicle_angular_velocity": 0,
        "vehicle_attitude": 0,
        "vehicle_attitude_setpoint": 0,
        "vehicle_rates_setpoint": 0,
        "actuator_motors": 0,
        "actuator_servos": 0,
        "tri_controller_status": 0,
    },  # high rate
}


def selected(profile: int) -> dict[str, int]:
    """{topic: interval ms} of an SDLOG_PROFILE bitmask: the union of its sets; a topic in several has the
    interval of the last set in bit order (PX4's initialize_configured_topics: "the logging rate of the last
    one will be used"); bits without topics here add nothing."""
    out: dict[str, int] = {}
    for bit in sorted(PROFILES):
        if profile >> bit & 1:
            out.update(PROFILES[bit])
    return out


class Samplers:
    """The values of each topic, read from one flight stack; ``epoch_us``: the UTC time of the clock's 0."""

    def __init__(self, stack, system_id: int, epoch_us: int = 0):
        self.stack = stack
        self.fc = stack.commander
        self.system_id = system_id
        self.epoch_us = epoch_us
        self.armed_time = 0
        self._imu_us = 0
        self._std_at, self._std = -1, None  # the estimator's sigmas, once per logged time
        self._checks_at, self._checks_ok = -1e9, False  # the preflight checks, looked at once a second
        self.by_name = {name: getattr(self, name) for name in TOPICS}

    # ------------------------------------------------------------- the state
    def _sigmas(self, us):
        if us != self._std_at:
            self._std_at, self._std = us, self.stack.estimator.std()
        return self._std

    def vehicle_local_position(self, us):
        fc = self.fc
        e = fc.estimate
        if e is None:
            return None
        p, v = e.position, e.velocity
        o = fc.origin or (NAN, NAN, NAN)
        std = self._sigmas(us)
        eph, epv = (float(max(std[0], std[1])), float(std[2])) if std is not None else (0.0, 0.0)
        h = e.horizontal_valid
        return (
            us,
            us,
            h,
            True,
            h,
            True,
            p[0],
            p[1],
            p[2],
            v[0],
            v[1],
            v[2],
            euler_from_rot(e.R)[2],
            fc.origin is not None,
            fc.origin is not None,
            0,
            o[0],
            o[1],
            o[2],
            eph,
            epv,
            not h,
        )

    def vehicle_global_position(self, us):
        e = self.fc.estimate
        if e is None or self.fc.origin is None:
            return None
        std = self._sigmas(us)
        eph, epv = (float(max(std[0], std[1])), float(std[2])) if std is not None else (0.0, 0.0)
        return (us, us, e.lat, e.lon, e.alt, e.alt, eph, epv, not e.horizontal_valid)

    def vehicle_attitude(self, us):
        e = self.fc.estimate
        if e is None:
            return None
        q = e.quaternion
        return (us, us, q[0], q[1], q[2], q[3])

    def vehicle_angular_velocity(self, us):
        e = self.fc.estimate
        if e is None:
            return None
        w = e.angular_velocity
        return (us, us, w[0], w[1], w[2])

    def _thrust_body(self, c):
        return (0.0, 0.0, -c.thrust / self.stack.controller.collective_max)

    def vehicle_attitude_setpoint(self, us):
        c = self.stack.control
        if c is None:
            return None
        q = rot_to_quat(c.R_d)
        return (us, 0.0, q[0], q[1], q[2], q[3], *self._thrust_body(c), c.integrator_frozen)

    def vehicle_rates_setpoint(self, us):
        c = self.stack.control
        if c is None:
            return None
        w = c.omega_d
        return (us, w[0], w[1], w[2], *self._thrust_body(c), False)

    def _position_reference(self):
        ref = self.fc.reference
        if ref is None or isinstance(ref, AttitudeReference):
            return None
        return ref

    def vehicle_local_position_setpoint(self, us):
        ref, c = self._position_reference(), self.stack.control
        if ref is None or c is None:
            return None
        p, v, a = ref.position, ref.velocity, ref.acceleration
        s = -c.thrust / self.stack.controller.collective_max
        R = c.R_d
        return (
            us,
            p[0],
            p[1],
            p[2],
            v[0],
            v[1],
            v[2],
            a[0],
            a[1],
            a[2],
            s * R[0][2],
            s * R[1][2],
            s * R[2][2],
            ref.yaw,
            NAN,
        )

    def trajectory_setpoint(self, us):
        ref = self._position_reference()
        if ref is None:
            return None
        p, v, a = ref.position, ref.velocity, ref.acceleration
        return (us, p[0], p[1], p[2], v[0], v[1], v[2], a[0], a[1], a[2], NAN, NAN, NAN, ref.yaw, NAN)

    def position_setpoint_triplet(self, us):
        fc = self.fc
        ref = self._position_reference()
        if ref is None or fc.origin is None or not fc.armed:
            return None
        lat, lon, alt = ned_to_geodetic(fc.origin, *ref.position)
        v = ref.velocity
        none = (0, False, 0, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN)
        current = (
            us,
            True,
            SETPOINT_TYPE.get(fc.mode, 0),
            v[0],
            v[1],
            v[2],
            lat,
            lon,
            alt,
            ref.yaw,
            NAN,
            NAN,
            self.stack.params["MPC_XY_CRUISE"],
        )
        return (us, *none, *current, *none)

    def _controls(self):
        out = self.stack.delivered
        return out, controls_from_actuators(self.stack.af, out.rotor_speeds, out.servo_angle)

    def actuator_motors(self, us):
        out, c = self._controls()
        m = (c[0], c[1], c[2]) if out.armed else (NAN, NAN, NAN)
        return (us, us, 0, *m, *(NAN,) * 9)

    def actuator_servos(self, us):
        out, c = self._controls()
        return (us, us, c[3] if out.armed else NAN, *(NAN,) * 7)

    def actuator_outputs(self, us):
        """pwm_out_sim's actuator_outputs: the PWM (us) of PWM_MAIN 1..8 (autopilot/control/outputs.py), 16 slots."""
        pwm = self.stack.output_pwm()
        return (us, OUTPUT_COUNT, *pwm, *(0.0,) * (16 - len(pwm)))

    def tri_controller_status(self, us):
        c = self.stack.control
        if c is None:
            return None
        a = c.allocation
        sat = sum(1 << i for i, s in enumerate(a.saturated) if s)
        return (
            us,
            *c.e_x,
            *c.e_v,
            *c.e_R,
            *c.e_Omega,
            *c.chi,
            c.thrust,
            *c.torque,
            *c.omega_d,
            *a.rotor_speeds,
            a.servo_angle,
            min(255, a.iterations),
            a.residual,
            sat,
            c.integrator_frozen,
            c.limited,
        )

    # ------------------------------------------------------------- sensors
    def sensor_combined(self, us):
        m = self.stack.last_sample
        if m is None or not self.stack.last_fields & 3:
            return None
        dt = max(0, min(0xFFFFFFFF, m.time_usec - self._imu_us)) if self._imu_us else 0
        self._imu_us = m.time_usec
        return (m.time_usec, m.xgyro, m.ygyro, m.zgyro, dt, 0, m.xacc, m.yacc, m.zacc, dt)

    def vehicle_magnetometer(self, us):
        m = self.stack.last_sample
        if m is None or not self.stack.last_fields & FIELDS_MAG:
            return None
        return (us, m.time_usec, self.stack.params.get_int("CAL_MAG0_ID"), m.xmag, m.ymag, m.zmag)

    def vehicle_air_data(self, us):
        m = self.stack.last_sample
        if m is None or not self.stack.last_fields & FIELDS_BARO:
            return None
        p = m.abs_pressure * 100.0
        rho = p / (287.1 * (m.temperature + 273.15))
        return (us, m.time_usec, 0, m.pressure_alt, p, m.temperature, rho)

    def vehicle_gps_position(self, us):
        g = self.stack.gps
        if g is None:
            return None
        vn, ve, vd = g.vn * 0.01, g.ve * 0.01, g.vd * 0.01
        return (
            us,
            g.time_usec,
            self.epoch_us + g.time_usec,
            0,
            g.lat * 1e-7,
            g.lon * 1e-7,
            g.alt * 1e-3,
            g.alt * 1e-3,
            g.fix_type,
            g.eph * 0.01 if g.eph != 65535 else NAN,
            g.epv * 0.01 if g.epv != 65535 else NAN,
            g.vel * 0.01,
            vn,
            ve,
            vd,
            math.radians(g.cog * 0.01) if g.cog != 65535 else NAN,
            True,
            g.satellites_visible,
        )

    def battery_status(self, us):
        b = self.fc.battery
        if not b.known:
            return None
        return (
            us,
            True,
            b.voltage,
            b.current,
            b.consumed,
            b.remaining,
            self.stack.params.get_int("BAT1_N_CELLS"),
            b.warning,
        )

    def manual_control_setpoint(self, us):
        m = self.fc.navigator.manual
        if m.time == -math.inf:
            return None
        return (us, int(m.time * 1e6), m.fresh(self.fc.time, 0.5), 2, m.roll, m.pitch, m.yaw, m.throttle)

    def estimator_status(self, us):
        est = self.stack.estimator
        h = est.health(self.fc.time)
        std = self._sigmas(us)
        r = est.test_ratio
        flags = (
            (1 if h.attitude else 0)
            | (6 if h.velocity else 0)
            | (8 if h.position else 0)
            | (16 if h.global_position else 0)
            | (32 if h.attitude and self.fc.estimate is not None else 0)
        )
        return (
            us,
            us,
            float(max(std[0], std[1])) if std is not None else NAN,
            float(std[2]) if std is not None else NAN,
            r.get("mag", 0.0),
            r.get("gps_vel", 0.0),
            r.get("gps_pos", 0.0),
            r.get("baro", 0.0),
            flags,
        )

    def estimator_innovations(self, us):
        i = self.stack.estimator.innovation
        if not i:
            return None
        p = i.get("gps_pos", (NAN, NAN, NAN))
        v = i.get("gps_vel", (NAN, NAN, NAN))
        m = i.get("mag", (NAN, NAN, NAN))
        return (
            us,
            us,
            float(v[0]),
            float(v[1]),
            float(v[2]),
            float(p[0]),
            float(p[1]),
            float(p[2]),
            float(i.get("baro", NAN)),
            float(m[0]),
            float(m[1]),
            float(m[2]),
        )

    # ------------------------------------------------------------- status
    def vehicle_status(self, us):
        fc = self.fc
        if fc.armed and not self.armed_time:
            self.armed_time = us
        elif not fc.armed:
            self.armed_time = 0
        if fc.time - self._checks_at >= 1.0:  # the checks are the costly part: once a second is enough
            self._checks_at, self._checks_ok = fc.time, not fc.preflight_problems()
        return (
            us,
            self.armed_time,
            2 if fc.armed else 1,
            13 if fc.terminated else NAV_STATE.get(fc.mode, 4),
            1,
            1,
            fc.failsafe is not None,
            15,
            self.system_id,
            1,
            self._checks_ok,
        )

    def vehicle_land_detected(self, us):
        s = self.fc.land_detector.state
        on_ground = s is LandedState.ON_GROUND
        return (us, False, on_ground, on_ground, on_ground, s is LandedState.LANDING)

    def failsafe_flags(self, us):
        fc = self.fc
        active = fc.failsafes.active
        e = fc.estimate
        return (
            us,
            e is None,
            e is None or not e.horizontal_valid,
            fc.origin is None or e is None,
            "offboard setpoints lost" in active,
            fc.home is None,
            "manual control lost" in active,
            "data link lost" in active,
            fc.battery.warning,
            "battery disconnected" in active,
            "geofence breached" in active,
            "attitude failure" in active,
            "motor failure" in active,
        )

    def home_position(self, us):
        fc = self.fc
        if fc.home is None or fc.origin is None:
            return None
        h = fc.home
        lat, lon, alt = ned_to_geodetic(fc.origin, *h)
        return (us, lat, lon, alt, h[0], h[1], h[2], fc.home_yaw, True, True, True)

    def mission_result(self, us):
        fc = self.fc
        store = fc.mission.store
        n = len(store.items)
        return (us, -1, store.current, n, n > 0, fc.plans.mission_state() == "complete")

    def vehicle_command(self, us, msg=None, source=(0, 0)):
        """A COMMAND_LONG / COMMAND_INT as it arrived (``msg``: its fields, x/y scaled to degrees for INT)."""
        if msg is None:
            return None
        x, y = (msg.x * 1e-7, msg.y * 1e-7) if hasattr(msg, "x") else (msg.param5, msg.param6)
        z = msg.z if hasattr(msg, "z") else msg.param7
        return (
            us,
            msg.param1,
            msg.param2,
            msg.param3,
            msg.param4,
            x,
            y,
            z,
            msg.command,
            msg.target_system,
            msg.target_component,
            source[0],
            source[1],
            True,
        )

    def parameter_update(self, us):
        return (us, 0)
