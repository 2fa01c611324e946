"""The plant link: HIL_SENSOR in, HIL_ACTUATOR_CONTROLS out, in lockstep.

The autopilot sends to ``4560 + instance``. Until the plant's first
HIL_SENSOR it sends a HEARTBEAT once a second (wall clock) so the plant
learns where it is; after that every HIL_SENSOR is answered with
HIL_ACTUATOR_CONTROLS (lockstep flag set, zeros while disarmed) before
anything else is done: the flight stack's critical path, the answer, then
the rest of the sample while the plant integrates. When the plant falls
silent the ground stations hear a 1 Hz BOOT or CRITICAL heartbeat and one
notice.
"""

from __future__ import annotations

import math
import time

from trisitl.foundation.airframe import Airframe
from trisitl.foundation.hil import (
    HIL_FLAG_LOCKSTEP,
    HIL_MODE_ARMED,
    HIL_MODE_CUSTOM,
    N_CONTROLS,
    controls_from_actuators,
)
from trisitl.foundation.mavlink_io import UdpLink, mavlink

from autopilot.events import NOTICE, WARNING
from autopilot.flight_stack import FlightStack

PLANT_HELLO_PERIOD = 1.0  # s of wall time between HEARTBEATs while the plant is silent
PLANT_SILENT_AFTER = 2.0  # s of wall time without HIL_SENSOR before the plant counts as silent


class HilLink:
    """The plant's UdpLink and the lockstep step on it.

    ``after_step(t)`` (the node's: missions, events, status, telemetry) runs after every
    answered sample; ``broadcast(msg)`` and ``heartbeat()`` (a HEARTBEAT of the vehicle's
    state) serve the plant-silent reports; ``drain_events()`` sends what the stack queued."""

    def __init__(self, link: UdpLink, stack: FlightStack, airframe: Airframe, tlog, after_step, broadcast,
                 heartbeat, drain_events, log):
        self.link = link
        self.stack = stack
        self.fc = stack.commander
        self.af = airframe
        self.tlog = tlog
        self.after_step = after_step
        self.broadcast = broadcast
        self.heartbeat = heartbeat
        self.drain_events = drain_events
        self.log = log
        self.connected = False
        self.steps = 0
        self._truth = None
        self._last_hello = -math.inf
        self._last_sensor_wall = -math.inf
        self._silence_reported = False
        self._answer = mavlink.MAVLink_hil_actuator_controls_message(0, [0.0] * N_CONTROLS, HIL_MODE_CUSTOM,
                                                                     HIL_FLAG_LOCKSTEP)

    def service(self) -> bool:
        """Handle the plant's next datagram (one step: [HIL_GPS], HIL_STATE_QUATERNION, HIL_SENSOR); False
        when none is queued. One at a time: a drain would end in a failing ``recvfrom`` before the answer."""
        msgs = self.link.poll(None, 1)
        gps = None
        for msg, _ in msgs:
            t = msg.get_type()
            if t == "HIL_SENSOR":
                self.on_hil_sensor(msg, gps)
                gps = None
            elif t == "HIL_STATE_QUATERNION":
                self.on_hil_state_quaternion(msg)
            elif t == "BATTERY_STATUS":
                self.stack.battery_status(msg)
            elif t == "HIL_GPS":
                if gps is not None:
                    self.on_hil_gps(gps)
                gps = msg  # fused after the answer to the HIL_SENSOR it came with
        if gps is not None:  # a fix with no HIL_SENSOR after it
            self.on_hil_gps(gps)
        return bool(msgs)

    def on_hil_state_quaternion(self, m) -> None:
        self._truth = m
        self.stack.ground_truth(m)

    def truth(self):
        """The plant's last HIL_STATE_QUATERNION (None before one): decoded here, after the answer, when the
        link leaves it undecoded (the EKF does not read it)."""
        raw = self.link.latest_raw.pop(mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, None)
        if raw is not None:
            try:
                self._truth = self.link.mav.decode(bytearray(raw))
            except Exception:  # a bad frame: keep the last good one
                pass
        return self._truth

    def on_hil_gps(self, m) -> None:
        self.stack.gps_fix(m)

    def on_hil_sensor(self, m, gps=None) -> None:
        """One lockstep step: the flight stack's critical path, the answer to the plant, then the
        rest of the sample (aiding sensors, the GPS fix that came with it, the estimator's
        deferred work) while the plant integrates."""
        if self.tlog is not None:
            self.tlog.set_time(m.time_usec)
        out = self.stack.sensor_sample(m)
        answer = self._answer  # one message object, its fields set and packed (by pymavlink) every step
        answer.time_usec = m.time_usec
        if out.armed:
            answer.controls = controls_from_actuators(self.af, out.rotor_speeds, out.servo_angle)
            answer.mode = HIL_MODE_CUSTOM | HIL_MODE_ARMED
        else:
            answer.controls = [0.0] * N_CONTROLS
            answer.mode = HIL_MODE_CUSTOM
        self.link.send(answer)
        self.stack.after_answer(gps)
        self._last_sensor_wall = time.monotonic()
        if not self.connected or self._silence_reported:
            if self._silence_reported and self.connected:
                self.fc.say(NOTICE, "Simulator back")
            self.connected = True
            self._silence_reported = False
            self.log(f"plant connected at t={m.time_usec * 1e-6:.3f} s")
        self.steps += 1
        self.after_step(m.time_usec * 1e-6)

    def silent(self) -> None:
        """No HIL_SENSOR now. Before the first one, and when the plant has been silent for
        PLANT_SILENT_AFTER s of wall time, keep a 1 Hz wall-clock heartbeat going (BOOT or
        CRITICAL) so ground stations see why nothing moves; say so once."""
        now = time.monotonic()
        if now - self._last_sensor_wall < PLANT_SILENT_AFTER or now - self._last_hello < PLANT_HELLO_PERIOD:
            return
        self._last_hello = now
        if not self.connected:  # tell the plant where we are
            self.link.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_TRICOPTER, mavlink.MAV_AUTOPILOT_PX4,
                                                             0, 0, 0, 3))
        hb = self.heartbeat()
        hb.system_status = mavlink.MAV_STATE_CRITICAL if self.connected else mavlink.MAV_STATE_BOOT
        self.broadcast(hb)
        if not self._silence_reported:
            self._silence_reported = True
            text = (f"Simulator silent: no HIL_SENSOR for {PLANT_SILENT_AFTER:.0f} s" if self.connected
                    else f"Waiting for the simulator on UDP {self.link.remote[1]}")
            self.fc.say(WARNING if self.connected else NOTICE, text)
            self.drain_events()
