"""The wire contract between the plant and the autopilot (and the GCS ports).

One place for what both sides of the HIL link must agree on: ports per
instance, system/component ids, HIL_SENSOR ``fields_updated`` bits, the
default home, and the actuator channel map of HIL_ACTUATOR_CONTROLS. The
plant and the autopilot import this module, never each other.

Actuator channel map (``HIL_ACTUATOR_CONTROLS.controls``, 16 floats):

| channel | actuator | range | physical value |
| --- | --- | --- | --- |
| 0 | rotor 1 (tail, on the servo arm) | 0..1 | rotor speed = value * rotor_speed_max (rpm) |
| 1 | rotor 2 (rear right, y = +l3) | 0..1 | rotor speed = value * rotor_speed_max |
| 2 | rotor 3 (rear left, y = -l3) | 0..1 | rotor speed = value * rotor_speed_max |
| 3 | tail servo | -1..1 | alpha = value * servo_angle_max (rad), positive tilts rotor 1's thrust toward +y |
| 4..15 | unused | 0 | |

Motor commands are linear in rotor *speed* (not thrust), so the autopilot's
resolver output maps through exactly; values outside the range are clipped
by the plant, non-finite values stop the rotor / hold the servo. Zeros (all
rotors stopped, servo centred) are what a disarmed autopilot sends.

Battery: a plant with a battery puts a BATTERY_STATUS (id 0) into the step's
datagram, before HIL_SENSOR, every ``1 / BATTERY_RATE`` s of plant time: the
cell voltages (mV, each cell the pack's voltage over the cell count), the
current (cA), the charge and energy drawn (mAh, hJ) and the remaining charge
(%), as a smart battery reports them (:func:`battery_status`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from trisitl_foundation.airframe import Airframe
from trisitl_foundation.mavlink_io import mavlink

# ---------------------------------------------------------------- ports, ids
# PX4's SITL layout (ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink) for instance N, system id N + 1:
#   simulator 4560 + N; GCS link local 18570 + N -> 14550 (every instance: one ground station sees the
#   fleet); API/offboard link local 14580 + N -> 14540 + N. trisitl's GCS link also sends to a port of the
#   instance's own, 14550 + N (the same port for instance 0), for a ground station that wants one vehicle
#   only (what `trisitl run --instance N` offered before fleets; the test harness listens there). A third
#   link of trisitl's, the view link, local 19270 + N, has no remote: it answers whoever talks to it and
#   streams HEARTBEAT only, unless asked for more (the 3-D viewer, docs/view.md).
PLANT_PORT_BASE = 4560  # plant listens here (+ instance), UDP, loopback
GCS_REMOTE_PORT = 14550  # QGroundControl / MAVProxy listen here: the shared ground-station port of a fleet
GCS_OWN_PORT_BASE = 14550  # + instance: this vehicle's own ground-station port
API_REMOTE_PORT_BASE = 14540  # MAVSDK / offboard APIs listen here (+ instance)
GCS_LOCAL_PORT_BASE = 18570  # autopilot's own end of the GCS link (PX4's)
API_LOCAL_PORT_BASE = 14580  # autopilot's own end of the API link (PX4's)
VIEW_LOCAL_PORT_BASE = 19270  # autopilot's own end of the view link (+ instance): streams only what it is asked for
LOOPBACK = "127.0.0.1"
MAX_INSTANCE = 200

AUTOPILOT_COMPONENT_ID = 1  # MAV_COMP_ID_AUTOPILOT1: MAVSDK wants heartbeats from component 1
PLANT_COMPONENT_ID = 51  # the simulator's messages; not a component GCSs look for


@dataclass(frozen=True)
class InstancePorts:
    """UDP ports of one instance. ``gcs_remote`` is the shared ground-station port (14550 unless a
    fleet is pointed elsewhere with ``--gcs-port``), ``gcs_own`` this instance's own one."""

    instance: int
    plant: int
    gcs_remote: int
    api_remote: int
    gcs_local: int
    api_local: int
    gcs_own: int
    view_local: int

    @property
    def system_id(self) -> int:
        return 1 + self.instance

    @property
    def gcs_remotes(self) -> tuple[int, ...]:
        """Where the GCS link sends: the shared port and the instance's own (once when they are one);
        a ``gcs_remote`` of 0 sends to the own port only."""
        if self.gcs_remote in (0, self.gcs_own):
            return (self.gcs_own,)
        return (self.gcs_remote, self.gcs_own)


def ports_for(instance: int, gcs_remote: int = GCS_REMOTE_PORT) -> InstancePorts:
    if not (0 <= instance <= MAX_INSTANCE):
        raise ValueError(f"instance must be 0..{MAX_INSTANCE}, got {instance}")
    if not (0 <= gcs_remote <= 65535):
        raise ValueError(f"ground-station port must be 1..65535 (0: none), got {gcs_remote}")
    return InstancePorts(
        instance,
        PLANT_PORT_BASE + instance,
        gcs_remote,
        API_REMOTE_PORT_BASE + instance,
        GCS_LOCAL_PORT_BASE + instance,
        API_LOCAL_PORT_BASE + instance,
        GCS_OWN_PORT_BASE + instance,
        VIEW_LOCAL_PORT_BASE + instance,
    )


# ------------------------------------------------------------ HIL_SENSOR bits
FIELDS_ACCEL = 0b111
FIELDS_GYRO = 0b111000
FIELDS_MAG = 0b111000000
FIELDS_BARO = 0b1101000000000  # abs pressure, pressure altitude, temperature
SENSOR_FIELDS = FIELDS_ACCEL | FIELDS_GYRO | FIELDS_MAG | FIELDS_BARO  # what the plant sends fresh every step

# PX4's default SITL home (Zurich)
DEFAULT_HOME = (47.397742, 8.545594, 488.0)  # lat deg, lon deg, alt m AMSL

HIL_MODE_CUSTOM = 1  # HIL_ACTUATOR_CONTROLS.mode: MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
HIL_MODE_ARMED = 128  # | MAV_MODE_FLAG_SAFETY_ARMED
HIL_FLAG_LOCKSTEP = 1  # HIL_ACTUATOR_CONTROLS.flags bit 0

MOTOR_CHANNELS = (0, 1, 2)
SERVO_CHANNEL = 3
N_CONTROLS = 16


def parse_home(text: str) -> tuple[float, float, float]:
    """``"LAT,LON,ALT"`` -> floats, checked."""
    parts = text.split(",")
    if len(parts) != 3:
        raise ValueError(f"home must be LAT,LON,ALT, got {text!r}")
    lat, lon, alt = (float(p) for p in parts)
    if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)):
        raise ValueError(f"home must be finite, got {text!r}")
    if not (-90.0 < lat < 90.0 and -180.0 <= lon <= 180.0 and -500.0 < alt < 10000.0):
        raise ValueError(f"home out of range: {text!r}")
    return lat, lon, alt


def controls_from_actuators(af: Airframe, rotor_speeds, servo_angle: float) -> list[float]:
    """Autopilot side: rpm and rad -> the 16 normalised controls."""
    a = af.actuators
    wmax = a.rotor_speed_max
    w1, w2, w3 = rotor_speeds  # channels 0, 1, 2 (MOTOR_CHANNELS), the servo on 3, written out: every step
    return [
        min(max(w1 / wmax, 0.0), 1.0),
        min(max(w2 / wmax, 0.0), 1.0),
        min(max(w3 / wmax, 0.0), 1.0),
        min(max(servo_angle / a.servo_angle_max, -1.0), 1.0),
        *_UNUSED,
    ]


_UNUSED = (0.0,) * (N_CONTROLS - 4)
assert MOTOR_CHANNELS == (0, 1, 2) and SERVO_CHANNEL == 3


def actuators_from_controls(af: Airframe, controls) -> tuple[tuple[float, float, float], float]:
    """Plant side: the 16 normalised controls -> (rotor speeds rpm, servo angle rad)."""
    wmax = af.actuators.rotor_speed_max
    amax = af.actuators.servo_angle_max
    speeds = []
    for ch in MOTOR_CHANNELS:
        v = controls[ch]
        speeds.append(min(max(v, 0.0), 1.0) * wmax if v == v else 0.0)
    s = controls[SERVO_CHANNEL]
    alpha = min(max(s, -1.0), 1.0) * amax if s == s else math.nan  # NaN: the plant holds the servo
    return (speeds[0], speeds[1], speeds[2]), alpha


# ------------------------------------------------------------ BATTERY_STATUS
BATTERY_RATE = 10.0  # Hz of plant time: the plant's BATTERY_STATUS
_NO_CELL = 65535  # UINT16_MAX: a cell that is not there


def battery_status(
    voltage: float,
    current: float | None,
    consumed_ah: float | None,
    energy_j: float | None,
    remaining: float | None,
    cells: int,
    charge_state: int = 0,
):
    """A BATTERY_STATUS of one LiPo pack: ``voltage`` V over ``cells`` cells, ``current`` A, the charge
    (Ah) and energy (J) drawn, ``remaining`` 0..1 (None: each unknown), ``charge_state`` a
    MAV_BATTERY_CHARGE_STATE (0: undefined)."""
    cell = min(max(int(round(voltage * 1000.0 / cells)), 0), _NO_CELL - 1)
    volts = [cell] * min(cells, 10) + [_NO_CELL] * (10 - min(cells, 10))
    pct = -1 if remaining is None else min(max(int(round(remaining * 100.0)), 0), 100)
    return mavlink.MAVLink_battery_status_message(
        0,
        mavlink.MAV_BATTERY_FUNCTION_ALL,
        mavlink.MAV_BATTERY_TYPE_LIPO,
        32767,
        volts,
        -1 if current is None else min(max(int(round(current * 100.0)), -1), 32767),
        -1 if consumed_ah is None else int(round(consumed_ah * 1000.0)),
        -1 if energy_j is None else int(round(energy_j * 0.01)),
        pct,
        0,
        charge_state,
    )


def battery_reading(m) -> tuple[float, float, float | None, float | None]:
    """BATTERY_STATUS -> (voltage V, current A or NaN, remaining 0..1 or None, charge drawn Ah or None): the
    cells summed (cell 0 alone: the pack's, when the others are absent)."""
    v = sum(c for c in m.voltages if c != _NO_CELL) * 1e-3
    i = m.current_battery * 0.01 if m.current_battery >= 0 else math.nan
    return (
        v,
        i,
        m.battery_remaining * 0.01 if m.battery_remaining >= 0 else None,
        m.current_consumed * 1e-3 if m.current_consumed >= 0 else None,
    )
