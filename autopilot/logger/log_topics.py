"""PX4's logged topics, as this vehicle has them: formats (PX4's names and types), profiles and rates, pure.

Each topic is a :class:`trisitl_foundation.ulog.Topic` with the fields of
PX4-Autopilot's ``msg/<Name>.msg`` this vehicle can fill (a subset of each
message, in PX4's order, with PX4's names and types), and a sampler that
reads the flight stack's state (estimate, controller output ``control``,
commander, navigator, last sensor sample and fix) and makes the topic's
``D`` message, or None when the vehicle has nothing to say (no estimate yet,
no controller step). ``tri_controller_status`` is this vehicle's own: the
paper's quantities of the last control step.

Their samplers are in :mod:`autopilot.logger.samplers`.

When each is logged (``SDLOG_PROFILE`` bits -> intervals, PX4's
``src/modules/logger/logged_topics.cpp``) is :data:`PROFILES`; how often a
topic is looked at is its :data:`SOURCE` (every sample, every control step,
on change, on a new GPS fix). No files, no sockets, no clocks.
"""

from __future__ import annotations

import math

from trisitl_foundation.ulog import Topic

from autopilot.system.modes import Mode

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
