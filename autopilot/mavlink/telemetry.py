"""Telemetry: one builder per outgoing MAVLink message, and per-link streams.

Builders read the flight controller's state and return a pymavlink message
object; the shell packs it per link. Stream intervals run on the plant's
clock (simulated seconds), like everything in the autopilot.
"""

from __future__ import annotations

import heapq
import math
import zlib

from trisitl_foundation import VERSION as __version__
from trisitl_foundation.geodesy import ned_to_geodetic
from trisitl_foundation.hil import battery_status
from trisitl_foundation.mavlink_io import mavlink
from trisitl_foundation.rotations import euler_from_rot, rot_to_quat

from autopilot.control.controller import AttitudeReference
from autopilot.flight_stack import FlightStack
from autopilot.mavlink import standard_modes
from autopilot.mavlink.sensor_streams import SensorStreams
from autopilot.system.modes import Mode, custom_mode

CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    | mavlink.MAV_PROTOCOL_CAPABILITY_FTP  # autopilot/mavlink/ftp.py
)

S = mavlink  # MAV_SYS_STATUS_SENSOR bits below
SENSOR_GYRO = S.MAV_SYS_STATUS_SENSOR_3D_GYRO
SENSOR_ACCEL = S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
SENSOR_MAG = S.MAV_SYS_STATUS_SENSOR_3D_MAG
SENSOR_BARO = S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
SENSOR_GPS = S.MAV_SYS_STATUS_SENSOR_GPS
SENSOR_CONTROL = (
    S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | S.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)
SENSOR_AHRS = S.MAV_SYS_STATUS_AHRS
SENSOR_PREARM = S.MAV_SYS_STATUS_PREARM_CHECK

# Default stream rates (Hz of simulated time) per link kind, PX4-like "normal", "onboard" and "custom".
DEFAULT_RATES: dict[str, dict[str, float]] = {
    "gcs": {
        "HEARTBEAT": 1,
        "ESTIMATOR_STATUS": 1,
        "SYS_STATUS": 1,
        "EXTENDED_SYS_STATE": 1,
        "ATTITUDE": 20,
        "ATTITUDE_QUATERNION": 10,
        "LOCAL_POSITION_NED": 10,
        "GLOBAL_POSITION_INT": 10,
        "GPS_RAW_INT": 5,
        "HOME_POSITION": 0.5,
        "SERVO_OUTPUT_RAW": 5,
        "POSITION_TARGET_LOCAL_NED": 10,
        "ATTITUDE_TARGET": 2,
        "VFR_HUD": 4,
        "MISSION_CURRENT": 1,
        "ORBIT_EXECUTION_STATUS": 2,
        "BATTERY_STATUS": 0.5,
        "CURRENT_MODE": 0.5,
        "FENCE_STATUS": 1,
        "SCALED_PRESSURE": 1,
    },
    "api": {
        "HEARTBEAT": 1,
        "ESTIMATOR_STATUS": 1,
        "SYS_STATUS": 1,
        "EXTENDED_SYS_STATE": 2,
        "ATTITUDE": 20,
        "ATTITUDE_QUATERNION": 30,
        "LOCAL_POSITION_NED": 30,
        "GLOBAL_POSITION_INT": 30,
        "GPS_RAW_INT": 5,
        "HOME_POSITION": 0.5,
        "SERVO_OUTPUT_RAW": 5,
        "POSITION_TARGET_LOCAL_NED": 10,
        "ATTITUDE_TARGET": 10,
        "VFR_HUD": 4,
        "MISSION_CURRENT": 1,
        "ORBIT_EXECUTION_STATUS": 2,
        "BATTERY_STATUS": 0.5,
        "CURRENT_MODE": 0.5,
        "FENCE_STATUS": 1,
        "SCALED_PRESSURE": 1,
        "SYSTEM_TIME": 1,
    },
    # the view link (autopilot/mavlink/gcs_links.py): a link's HEARTBEAT, the rest on request, as PX4's custom mode
    "view": {"HEARTBEAT": 1},
}


def _version_word() -> int:
    parts = [int(p) for p in __version__.split(".")[:3]] + [0, 0, 0]
    return (parts[0] << 24) | (parts[1] << 16) | (parts[2] << 8) | mavlink.FIRMWARE_VERSION_TYPE_DEV


class Telemetry:
    """Builds messages from the flight stack's state (its commander's, estimator's and controller's)."""

    def __init__(self, stack: FlightStack, system_id: int):
        self.stack = stack
        self.fc = stack.commander
        self.system_id = system_id
        self._text_id = 0
        self.builders = {
            "HEARTBEAT": self.heartbeat,
            "SYS_STATUS": self.sys_status,
            "EXTENDED_SYS_STATE": self.extended_sys_state,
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
            "MISSION_CURRENT": self.mission_current,
            "AUTOPILOT_VERSION": self.autopilot_version,
            "ESTIMATOR_STATUS": self.estimator_status,
            "ORBIT_EXECUTION_STATUS": self.orbit_execution_status,
            "BATTERY_STATUS": self.battery_status,
            "FENCE_STATUS": self.fence_status,
            "DEBUG_VECT": self.debug_vect,
        }
        self._debug_next = 0  # which of DEBUG_VECTS the next DEBUG_VECT stream message carries
        self.sensors = SensorStreams(stack)  # HIGHRES_IMU, ODOMETRY, SYSTEM_TIME, ground truth, ...
        self.builders.update(self.sensors.builders())
        self.ids = {getattr(mavlink, f"MAVLINK_MSG_ID_{name}"): name for name in self.builders}
        # standard modes (autopilot/mavlink/standard_modes.py): messages of pymavlink's development dialect
        self.builders["CURRENT_MODE"] = lambda: standard_modes.current_mode(self.fc)
        self.builders["AVAILABLE_MODES_MONITOR"] = standard_modes.available_modes_monitor
        self.ids.update(
            {
                getattr(standard_modes.dialect, f"MAVLINK_MSG_ID_{name}"): name
                for name in ("CURRENT_MODE", "AVAILABLE_MODES_MONITOR")
            }
        )

    @property
    def time_boot_ms(self) -> int:
        return int(self.fc.time * 1000) & 0xFFFFFFFF

    # ----------------------------------------------------------------- status
    def heartbeat(self):
        fc = self.fc
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_HIL_ENABLED
        if fc.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if fc.mode in (Mode.HOLD, Mode.TAKEOFF, Mode.LAND, Mode.RTL, Mode.MISSION, Mode.FOLLOW):
            base |= (
                mavlink.MAV_MODE_FLAG_AUTO_ENABLED
                | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
                | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
            )
        else:
            base |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
            if fc.mode in (Mode.OFFBOARD, Mode.ORBIT):
                base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if fc.failsafe:
            status = mavlink.MAV_STATE_CRITICAL
        elif fc.armed:
            status = mavlink.MAV_STATE_ACTIVE
        else:
            status = mavlink.MAV_STATE_STANDBY
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_TRICOPTER, mavlink.MAV_AUTOPILOT_PX4, base, custom_mode(fc.mode), status, 3
        )

    def sensor_bits(self) -> tuple[int, int, int]:
        fc = self.fc
        h = self.stack.estimator.health(fc.time)
        present = (
            SENSOR_GYRO
            | SENSOR_ACCEL
            | SENSOR_MAG
            | SENSOR_BARO
            | SENSOR_GPS
            | SENSOR_CONTROL
            | SENSOR_AHRS
            | SENSOR_PREARM
        )
        enabled = present if fc.armed else present & ~SENSOR_CONTROL
        health = SENSOR_CONTROL
        for bit, ok in (
            (SENSOR_GYRO, h.gyro),
            (SENSOR_ACCEL, h.accel),
            (SENSOR_MAG, h.mag),
            (SENSOR_BARO, h.baro),
            (SENSOR_GPS, h.gps),
            (SENSOR_AHRS, h.attitude and h.position),
        ):
            if ok:
                health |= bit
        if not fc.preflight_problems():
            health |= SENSOR_PREARM
        return present, enabled, health

    def sys_status(self):
        present, enabled, health = self.sensor_bits()
        b = self.fc.battery
        if not b.known:  # no battery: unknown, as MAVLink says
            return mavlink.MAVLink_sys_status_message(present, enabled, health, 0, 65535, -1, -1, 0, 0, 0, 0, 0, 0)
        bit = S.MAV_SYS_STATUS_SENSOR_BATTERY
        current = int(round(b.current * 100.0)) if b.current == b.current else -1
        return mavlink.MAVLink_sys_status_message(
            present | bit,
            enabled | bit,
            health | bit if b.warning == 0 else health,
            0,
            min(int(round(b.voltage * 1000.0)), 65534),
            min(current, 32767),
            int(round(b.remaining * 100.0)),
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def battery_status(self):
        """BATTERY_STATUS of the battery estimate (None without a battery); charge_state the warning level."""
        b = self.fc.battery
        if not b.known:
            return None
        return battery_status(
            b.voltage,
            b.current if b.current == b.current else None,
            b.consumed,
            None,
            b.remaining,
            self.stack.params.get_int("BAT1_N_CELLS"),
            b.warning + 1,
        )

    def estimator_status(self):
        """ESTIMATOR_STATUS: solution flags, innovation test ratios (1 = at the gate) and accuracies."""
        fc = self.fc
        est = self.stack.estimator
        h = est.health(fc.time)
        flags = 0
        for bit, ok in (
            (mavlink.ESTIMATOR_ATTITUDE, h.attitude),
            (mavlink.ESTIMATOR_VELOCITY_HORIZ | mavlink.ESTIMATOR_VELOCITY_VERT, h.velocity),
            (mavlink.ESTIMATOR_POS_HORIZ_REL, h.position),
            (mavlink.ESTIMATOR_POS_HORIZ_ABS, h.global_position),
            (mavlink.ESTIMATOR_POS_VERT_ABS, h.attitude and fc.estimate is not None),
        ):
            if ok:
                flags |= bit
        ratio = est.test_ratio
        std = est.std()
        return mavlink.MAVLink_estimator_status_message(
            int(fc.time * 1e6),
            flags,
            ratio.get("gps_vel", 0.0),
            ratio.get("gps_pos", 0.0),
            ratio.get("baro", 0.0),
            ratio.get("mag", 0.0),
            0.0,
            0.0,
            float(max(std[0], std[1])) if std is not None else 0.0,
            float(std[2]) if std is not None else 0.0,
        )

    def orbit_execution_status(self):
        """ORBIT_EXECUTION_STATUS while orbiting (None otherwise): the signed radius, the centre in
        MAV_FRAME_GLOBAL (lat/lon degE7, altitude AMSL)."""
        fc = self.fc
        if fc.mode is not Mode.ORBIT or fc.origin is None:
            return None
        centre, z, radius = fc.navigator.orbit_circle()
        lat, lon, alt = ned_to_geodetic(fc.origin, centre[0], centre[1], z)
        return mavlink.MAVLink_orbit_execution_status_message(
            int(fc.time * 1e6), radius, mavlink.MAV_FRAME_GLOBAL, int(round(lat * 1e7)), int(round(lon * 1e7)), alt
        )

    def fence_status(self):
        """FENCE_STATUS while a geofence is enabled (None otherwise), on the plant clock: a predicted
        breach counts as one (autopilot/commander/monitors.py GeofenceBreach)."""
        g = self.fc.geofence
        if not g.current_fence(self.fc).enabled:
            return None
        return mavlink.MAVLink_fence_status_message(
            int(g.breach is not None), g.count & 0xFFFF, g.kind, int(g.time * 1000) & 0xFFFFFFFF
        )

    def extended_sys_state(self):
        return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, int(self.fc.landed))

    def autopilot_version(self):
        uid = 0x7472690000000000 | self.system_id  # "tri" + system id
        return mavlink.MAVLink_autopilot_version_message(
            CAPABILITIES, _version_word(), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid
        )

    # ------------------------------------------------------------- the state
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

    MISSION_STATES = {
        "none": mavlink.MISSION_STATE_NO_MISSION,
        "not_started": mavlink.MISSION_STATE_NOT_STARTED,
        "active": mavlink.MISSION_STATE_ACTIVE,
        "paused": mavlink.MISSION_STATE_PAUSED,
        "complete": mavlink.MISSION_STATE_COMPLETE,
    }

    def mission_current(self):
        fc = self.fc
        store = fc.mission.store
        return mavlink.MAVLink_mission_current_message(
            store.current,
            len(store.items),
            self.MISSION_STATES[fc.mission_state()],
            1 if fc.mode is Mode.MISSION else 0,
        )

    # --------------------------------------------------------------- events
    def statustexts(self, severity: int, text: str) -> list:
        """STATUSTEXT, chunked (MAVLink 2 id / chunk_seq) when longer than 50 characters."""
        raw = text.encode("ascii", "replace")[: 50 * 8]
        if len(raw) <= 50:
            return [mavlink.MAVLink_statustext_message(severity, raw, 0, 0)]
        self._text_id = self._text_id % 65535 + 1
        chunks = [raw[i : i + 50] for i in range(0, len(raw), 50)]
        return [mavlink.MAVLink_statustext_message(severity, c, self._text_id, k) for k, c in enumerate(chunks)]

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


def stream_phase(name: str, interval: float) -> float:
    """Where in its interval a stream's messages fall (s): a fixed fraction of it per message name (its CRC-32),
    HEARTBEAT at 0. Streams that all started at 0 would all be due at once on every common multiple of their
    intervals (at each whole second about twenty messages a link, several hundred microseconds of one step's
    work, while the plant waits); spread out, each step carries a few, inside the time the plant integrates.
    PX4's streams fall where their own timers put them, just as apart. The same for every link (a message due
    on both is built once) and every run (lockstep stays deterministic)."""
    if name == "HEARTBEAT":
        return 0.0
    return zlib.crc32(name.encode()) / 2**32 * interval


class Streams:
    """Message intervals of one link, on the plant clock."""

    def __init__(self, rates_hz: dict[str, float]):
        self.default = {name: 1.0 / hz for name, hz in rates_hz.items()}
        self.interval = dict(self.default)
        self.next_due = {name: stream_phase(name, iv) for name, iv in self.interval.items()}
        self._heap: list | None = None  # (next due, place in ``interval``, name): built at the next due()

    def set_interval(self, name: str, interval_us: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 stop, 0 default, else microseconds."""
        if interval_us < 0:
            self.interval.pop(name, None)
        elif interval_us == 0:
            if name in self.default:
                self.interval[name] = self.default[name]
            else:
                self.interval.pop(name, None)
        else:
            self.interval[name] = interval_us * 1e-6
        self.next_due[name] = 0.0
        self._heap = None

    def due(self, t: float) -> list[str]:
        """The streams due at ``t``, in the order of ``interval``; each one's next time set. A heap on the
        next times: a step looks at the streams due, not at all of them (about twenty a link, 250 steps
        a simulated second)."""
        heap = self._heap
        if heap is None:
            next_due = self.next_due
            heap = self._heap = [(next_due.get(name, 0.0), k, name) for k, name in enumerate(self.interval)]
            heapq.heapify(heap)
        if not heap or t + 1e-9 < heap[0][0]:
            return []
        taken = []
        interval, next_due = self.interval, self.next_due
        while heap and t + 1e-9 >= heap[0][0]:
            nd, k, name = heapq.heappop(heap)
            iv = interval[name]
            nd += iv
            if nd <= t:  # behind (a start, a gap): the next one after t, in the stream's own phase
                nd += (math.floor((t - nd) / iv) + 1) * iv
            next_due[name] = nd
            taken.append((k, name, nd))
        for k, name, nd in taken:
            heapq.heappush(heap, (nd, k, name))
        if len(taken) > 1:
            taken.sort()
        return [name for _, name, _ in taken]
