"""Telemetry people plot and test tooling reads, beside :mod:`.telemetry`'s: one builder per message.

- HIGHRES_IMU: the last HIL_SENSOR as the autopilot took it (after failure
  injection: ``fields_updated`` says what was fresh; the pressure and its
  altitude after the barometer's calibrated offset), SI units, body FRD.
- SCALED_PRESSURE: that sample's barometer (hPa, centi-degrees Celsius).
- ODOMETRY: the state estimate, MAV_FRAME_LOCAL_NED pose, body-FRD velocity
  and rates (as PX4 sends it), the covariance diagonals from the EKF (NaN:
  unknown, the ground-truth estimator keeps none).
- SYSTEM_TIME: the host's clock (UNIX time, as PX4 SITL sends it) and the
  plant's clock since boot.
- HIL_STATE_QUATERNION: the simulator's ground truth as the plant sent it,
  re-sent under the vehicle's ids (PX4 SITL serves it to its MAVSDK test
  harness); streamed only to a link that asks for it with SET_MESSAGE_INTERVAL.
- ACTUATOR_OUTPUT_STATUS: as PX4's stream of actuator_outputs: ``active`` the
  number of outputs (8, PWM_MAIN 1..8), ``actuator[0..7]`` their PWM (us):
  rotors 1-3, the tail servo, the peripherals (autopilot/control/outputs.py).
- PROTOCOL_VERSION: MAVLink 2 (on request only).

Every builder runs after the lockstep answer, at its stream's rate on the
plant's clock (node.py); none adds work to the critical path.
"""

from __future__ import annotations

import math
import time

from trisitl_foundation.mavlink_io import mavlink
from trisitl_foundation.mavlink_protocol_version import MAVLink_protocol_version_message

UNKNOWN_COVARIANCE = [math.nan] + [0.0] * 20  # MAVLink: NaN in the first element, covariance unknown
DIAGONAL = (0, 6, 11, 15, 18, 20)  # the diagonal's places in a 6x6 upper triangle, row-major


def _upper_triangle(diagonal) -> list[float]:
    out = [0.0] * 21
    for k, v in zip(DIAGONAL, diagonal):
        out[k] = float(v)
    return out


class SensorStreams:
    """``truth()`` gives the plant's last HIL_STATE_QUATERNION (or None); ``clock()`` the host's UNIX time (s)."""

    def __init__(self, stack, truth=lambda: None, clock=time.time):
        self.stack = stack
        self.fc = stack.commander
        self.truth = truth
        self.clock = clock

    def builders(self) -> dict:
        return {
            "HIGHRES_IMU": self.highres_imu,
            "SCALED_PRESSURE": self.scaled_pressure,
            "ODOMETRY": self.odometry,
            "SYSTEM_TIME": self.system_time,
            "HIL_STATE_QUATERNION": self.hil_state_quaternion,
            "ACTUATOR_OUTPUT_STATUS": self.actuator_output_status,
            "PROTOCOL_VERSION": self.protocol_version,
        }

    @property
    def _ms(self) -> int:
        return int(self.fc.time * 1000) & 0xFFFFFFFF

    def highres_imu(self):
        m = self.stack.last_sample
        if m is None:
            return None
        pressure, altitude = self.stack.baro_reading(m)  # after CAL_BARO0_OFF, as PX4's vehicle_air_data
        return mavlink.MAVLink_highres_imu_message(
            m.time_usec,
            m.xacc,
            m.yacc,
            m.zacc,
            m.xgyro,
            m.ygyro,
            m.zgyro,
            m.xmag,
            m.ymag,
            m.zmag,
            pressure,
            0.0,
            altitude,
            m.temperature,
            self.stack.last_fields & 0xFFFF,
        )

    def scaled_pressure(self):
        m = self.stack.last_sample
        if m is None:
            return None
        return mavlink.MAVLink_scaled_pressure_message(self._ms, m.abs_pressure, 0.0, int(round(m.temperature * 100.0)))

    def odometry(self):
        fc = self.fc
        e = fc.estimate
        if e is None:
            return None
        R, v, w, p = e.R, e.velocity, e.angular_velocity, e.position
        # the velocity in the body frame: R^T v
        vb = [R[0][i] * v[0] + R[1][i] * v[1] + R[2][i] * v[2] for i in range(3)]
        std = self.stack.estimator.std()
        if std is None:
            pose_cov = vel_cov = UNKNOWN_COVARIANCE
        else:  # the EKF's error state: dp (0-2), dv NED (3-5), dtheta body (6-8); it keeps no rate covariance,
            # and its velocity block is NED while ODOMETRY's velocity is body FRD: that one is left unknown
            pose_cov = _upper_triangle([s * s for s in (*std[0:3], *std[6:9])])
            vel_cov = UNKNOWN_COVARIANCE
        return mavlink.MAVLink_odometry_message(
            int(fc.time * 1e6),
            mavlink.MAV_FRAME_LOCAL_NED,
            mavlink.MAV_FRAME_BODY_FRD,
            p[0],
            p[1],
            p[2],
            list(e.quaternion),
            vb[0],
            vb[1],
            vb[2],
            w[0],
            w[1],
            w[2],
            pose_cov,
            vel_cov,
            0,
            mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT,
            100 if e.horizontal_valid else 0,
        )

    def system_time(self):
        return mavlink.MAVLink_system_time_message(int(self.clock() * 1e6), self._ms)

    def hil_state_quaternion(self):
        return self.truth()

    def actuator_output_status(self):
        pwm = self.stack.output_pwm()
        return mavlink.MAVLink_actuator_output_status_message(
            int(self.fc.time * 1e6), len(pwm), [float(v) for v in pwm] + [0.0] * (32 - len(pwm))
        )

    @staticmethod
    def protocol_version():
        return MAVLink_protocol_version_message(200, 100, 200)
