"""The vehicle's status as MAVLink messages: HEARTBEAT, SYS_STATUS, ESTIMATOR_STATUS, BATTERY_STATUS, the
orbit, fence and mission status, AUTOPILOT_VERSION and STATUSTEXT (one builder per message, read from the flight
stack; :class:`autopilot.mavlink.telemetry.Telemetry` streams them)."""

from __future__ import annotations

from trisitl_foundation import VERSION as __version__
from trisitl_foundation.geodesy import ned_to_geodetic
from trisitl_foundation.hil import battery_status
from trisitl_foundation.mavlink_io import mavlink

from autopilot.flight_stack import FlightStack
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


def _version_word() -> int:
    parts = [int(p) for p in __version__.split(".")[:3]] + [0, 0, 0]
    return (parts[0] << 24) | (parts[1] << 16) | (parts[2] << 8) | mavlink.FIRMWARE_VERSION_TYPE_DEV


class StatusMessages:
    """The status messages of one vehicle (its flight stack's commander and estimator)."""

    def __init__(self, stack: FlightStack, system_id: int):
        self.stack = stack
        self.fc = stack.commander
        self.system_id = system_id
        self._text_id = 0

    def builders(self) -> dict:
        """The streamed ones by message name."""
        return {
            "HEARTBEAT": self.heartbeat,
            "SYS_STATUS": self.sys_status,
            "EXTENDED_SYS_STATE": self.extended_sys_state,
            "MISSION_CURRENT": self.mission_current,
            "AUTOPILOT_VERSION": self.autopilot_version,
            "ESTIMATOR_STATUS": self.estimator_status,
            "ORBIT_EXECUTION_STATUS": self.orbit_execution_status,
            "BATTERY_STATUS": self.battery_status,
            "FENCE_STATUS": self.fence_status,
        }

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
        if not self.fc.current_fence().enabled:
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
            self.MISSION_STATES[fc.plans.mission_state()],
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
