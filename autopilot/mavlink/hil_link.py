"""The plant link: HIL_SENSOR in, HIL_ACTUATOR_CONTROLS out, in lockstep.

The autopilot sends to ``4560 + instance``. While the plant is silent (before
its first HIL_SENSOR, and whenever it has fallen silent: a restarted plant
must learn where we are again) it sends the plant a HEARTBEAT once a second
(wall clock); every HIL_SENSOR is answered with HIL_ACTUATOR_CONTROLS
(lockstep flag set, zeros while disarmed) before anything else is done: the
flight stack's critical path, the answer, then the rest of the sample while
the plant integrates.

The link is a pair (docs/sitl.md, "Pairing"): only datagrams from the plant's
own address are read (anything else is counted as ``foreign`` and refused),
and only a sample one step after the last one is flown. A sample stamped
like the last one is the plant's re-send of a step whose answer was lost: it
is answered again with the same answer, not flown twice (``repeats``). A time
that jumps (backward, or more than STEP_TOLERANCE steps ahead) is refused
(``time_jumps``), unless NEW_SESSION_AFTER samples in a row (the same step
re-sent, or each one step on) keep a clock of their own: a new plant session
(a restarted plant; ahead of ours: samples lost before the plant locked on to
us, e.g. a backlog that overflowed our socket while we started). Then the vehicle is
disarmed, its estimator and home reset, it says so, and flies on with the new
clock mapped onto its own (the autopilot's time never goes backward: its
timers, streams and logs keep counting).

When the plant falls silent the ground stations keep hearing, on the wall
clock, a 1 Hz HEARTBEAT (BOOT before the first sample, CRITICAL after) and
SYS_STATUS with the plant's sensors unhealthy, and one STATUSTEXT; arming is
refused until the plant is back. Loss and refusal counts go out as a
STATUSTEXT and a console line at most every REPORT_PERIOD_S of wall time.
"""

from __future__ import annotations

import math
import time

from trisitl_foundation import compiled
from trisitl_foundation.airframe import Airframe
from trisitl_foundation.hil import (
    HIL_FLAG_LOCKSTEP,
    HIL_MODE_ARMED,
    HIL_MODE_CUSTOM,
    N_CONTROLS,
    controls_from_actuators,
)
from trisitl_foundation.mavlink_io import UdpLink, mavlink

from autopilot.system.events import INFO, NOTICE, WARNING
from autopilot.flight_stack import FlightStack
from autopilot.mavlink.status_messages import (
    SENSOR_ACCEL,
    SENSOR_AHRS,
    SENSOR_BARO,
    SENSOR_GPS,
    SENSOR_GYRO,
    SENSOR_MAG,
    SENSOR_PREARM,
)

_HIL_SENSOR = mavlink.MAVLink_hil_sensor_message
_HIL_STATE_QUATERNION = mavlink.MAVLink_hil_state_quaternion_message
_HIL_GPS = mavlink.MAVLink_hil_gps_message
_BATTERY_STATUS = mavlink.MAVLink_battery_status_message

PLANT_HELLO_PERIOD = 1.0  # s of wall time between HEARTBEATs while the plant is silent
PLANT_SILENT_AFTER = 2.0  # s of wall time without HIL_SENSOR before the plant counts as silent
STEP_TOLERANCE = 2  # a sample more than this many plant steps after the last one is a time jump
FIRST_STEP_MAX_US = 100_000  # the plant's step is learnt from a session's first two samples, at most this far apart
NEW_SESSION_AFTER = 5  # refused samples in a row on a steady clock of their own: a new plant session
REPORT_PERIOD_S = 10.0  # s of wall time between two reports of the link's counters
PLANT_SENSORS = SENSOR_GYRO | SENSOR_ACCEL | SENSOR_MAG | SENSOR_BARO | SENSOR_GPS | SENSOR_AHRS | SENSOR_PREARM
LINK_LOST = "no data from the simulator"  # the pre-arm problem while the plant is silent
KERNELS_AFTER_STEPS = 250  # answered samples (1 s at 250 Hz) before the controller's kernels may load in the background
KERNELS_PACED_S = 0.2  # ... if they took this much wall time or more (a paced pair: speed 5x or less at 250 Hz)


class HilLink:
    """The plant's UdpLink and the lockstep step on it.

    ``after_step(t)`` (the node's: missions, events, status, telemetry) runs after every
    answered sample; ``broadcast(msg)``, ``heartbeat()`` (a HEARTBEAT of the vehicle's
    state) and ``sys_status()`` serve the plant-silent reports; ``drain_events()`` sends what
    the stack queued."""

    def __init__(
        self,
        link: UdpLink,
        stack: FlightStack,
        airframe: Airframe,
        tlog,
        after_step,
        broadcast,
        heartbeat,
        drain_events,
        log,
        sys_status=None,
    ):
        self.link = link
        self.plant = link.remote  # the only address HIL is read from
        self.stack = stack
        self.fc = stack.commander
        self.af = airframe
        self.tlog = tlog
        self.after_step = after_step
        self.broadcast = broadcast
        self.heartbeat = heartbeat
        self.sys_status = sys_status
        self.drain_events = drain_events
        self.log = log
        self.connected = False
        self.steps = 0
        self.repeats = 0  # re-sent samples (our answer was lost or late): answered again, not flown
        self.time_jumps = 0  # samples off the clock: refused
        self.foreign = 0  # datagrams from anyone but the plant (or without a HIL_SENSOR): refused
        self.sessions = 0  # plant sessions seen (1 once connected; more: the plant restarted)
        self._last_t = 0  # plant time_usec of the last sample flown
        self._max_step = 0  # how far after it the next may be, us (0: the step is not known yet)
        self._step = 0
        self._offset = 0  # autopilot time_usec - plant time_usec (non-zero after a new plant session)
        self._candidate = (0, 0)  # (time_usec, count) of the refused samples that may be a new session
        self._answer_buf: bytes | None = None  # the last answer, packed: what a re-sent sample gets
        self._reported = (-math.inf, 0)  # (wall, sum of the counters) at the last report
        self._truth = None
        self._last_hello = -math.inf
        self._last_sensor_wall = -math.inf
        self._first_wall = 0.0  # wall time of the first sample answered
        self._silence_reported = False
        # the ground-truth estimator answers a sample only with its truth: a plant that sends HIL_STATE_QUATERNION
        # in a datagram of its own after the sample (ours) has the sample wait for it (``_pending``)
        self.truth_first = False  # the estimator reads HIL_STATE_QUATERNION (set by the node)
        self._truth_separate = False  # the plant sends the truth apart from the sample (seen once)
        self._pending: tuple | None = None  # (HIL_SENSOR, its GPS fix, plant time_usec) waiting for its truth
        self._answer = mavlink.MAVLink_hil_actuator_controls_message(
            0, [0.0] * N_CONTROLS, HIL_MODE_CUSTOM, HIL_FLAG_LOCKSTEP
        )

    def service(self) -> bool:
        """Handle the plant's next datagram: a step's sample ([HIL_GPS], [BATTERY_STATUS], HIL_SENSOR, and
        HIL_STATE_QUATERNION where a plant sends it all in one) or its ground truth alone (HIL_STATE_QUATERNION,
        after the sample; left undecoded with the EKF, so nothing comes back here); False when nothing was
        handed over. One at a time: a drain would end in a failing ``recvfrom`` before the answer."""
        msgs = self.link.poll(None, 1)
        if not msgs:
            return False
        m, addr = msgs[-1]
        kind = type(m)
        if addr != self.plant or kind is not _HIL_SENSOR:
            if addr == self.plant and kind is _HIL_STATE_QUATERNION and len(msgs) == 1:
                self._truth_alone(m)
                return True
            self.foreign += 1
            self._report()
            return True
        t = m.time_usec
        pending = self._pending
        if pending is not None:
            if t == pending[2]:  # the plant sent the step again: its truth is still to come
                return True
            self._pending = None  # a new step: the last one's truth is not coming (a plant that sends none)
            self._truth_separate = False
            self.on_hil_sensor(*pending)
        if not 0 < t - self._last_t <= self._max_step and not self._off_clock(t):
            return True
        self._last_t = t
        gps = self._rest(msgs, m) if len(msgs) > 1 or self._offset else None
        if (
            self.truth_first and self._truth_separate and not any(type(x) is _HIL_STATE_QUATERNION for x, _ in msgs)
        ):  # its truth is still to come
            self._pending = (m, gps, t)  # the ground-truth estimator flies it with its HIL_STATE_QUATERNION
            return True
        self.on_hil_sensor(m, gps, t)
        return True

    def _truth_alone(self, m) -> None:
        """A step's HIL_STATE_QUATERNION in a datagram of its own (after its sample): the ground truth; a
        sample waiting for it (ground-truth estimator) is flown now."""
        self._truth_separate = True
        t = m.time_usec
        if self._offset:
            m.time_usec += self._offset
        self.on_hil_state_quaternion(m)
        pending = self._pending
        if pending is not None and pending[2] == t:
            self._pending = None
            self.on_hil_sensor(*pending)

    def _rest(self, msgs, sensor):
        """The step's other messages, on our clock: ground truth and battery now, the GPS fix returned
        (fused after the answer to the HIL_SENSOR it came with)."""
        off = self._offset
        gps = None
        for msg, _ in msgs:
            kind = type(msg)
            if kind is _HIL_STATE_QUATERNION:
                if off:
                    msg.time_usec += off
                self.on_hil_state_quaternion(msg)
            elif kind is _HIL_GPS:
                if off:
                    msg.time_usec += off
                if gps is not None:
                    self.on_hil_gps(gps)
                gps = msg
            elif kind is _BATTERY_STATUS:
                self.stack.battery_status(msg)
        if off:
            sensor.time_usec += off
        return gps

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

    def on_hil_sensor(self, m, gps=None, plant_time_usec: int | None = None) -> None:
        """One lockstep step: the flight stack's critical path, the answer to the plant (stamped with
        the plant's time), then the rest of the sample (aiding sensors, the GPS fix that came with it,
        the estimator's deferred work) while the plant integrates."""
        if self.tlog is not None:
            self.tlog.set_time(m.time_usec)
        out = self.stack.sensor_sample(m)
        answer = self._answer  # one message object, its fields set and packed (by pymavlink) every step
        answer.time_usec = m.time_usec if plant_time_usec is None else plant_time_usec
        if out.armed:
            answer.controls = controls_from_actuators(self.af, out.rotor_speeds, out.servo_angle)
            answer.mode = HIL_MODE_CUSTOM | HIL_MODE_ARMED
        else:
            answer.controls = [0.0] * N_CONTROLS
            answer.mode = HIL_MODE_CUSTOM
        self._answer_buf = self.link.send(answer)
        self.stack.after_answer(gps)
        self._last_sensor_wall = time.monotonic()
        if not self.connected or self._silence_reported:
            self._back(m.time_usec)
        self.steps += 1
        if self.steps <= KERNELS_AFTER_STEPS:
            self._load_kernels_when_paced()
        if not self.steps & 1023:  # the counters' report, if due (every 4 s of simulated time at 250 Hz)
            self._report()
        self.after_step(m.time_usec * 1e-6)

    def _load_kernels_when_paced(self) -> None:
        """After the first KERNELS_AFTER_STEPS samples, when they came paced (at most a few times real time:
        the autopilot waits between them), the controller's kernels are loaded in the background, in that
        idle time, so that the first armed step finds them loaded; a pair flat out (--speed max) leaves them
        to that first armed step (numba's import and their load, 0.3 s once, only if it ever arms)."""
        if self.steps == 1:
            self._first_wall = time.monotonic()
        elif self.steps == KERNELS_AFTER_STEPS and time.monotonic() - self._first_wall >= KERNELS_PACED_S:
            compiled.in_background(self.stack.controller.load_kernels)

    # --------------------------------------------------------- off the clock
    def _off_clock(self, t: int) -> bool:
        """A sample not one step after the last: True when it is to be flown (a session's first two
        samples, or the first of a new session), else it was answered again (a re-send) or refused."""
        d = t - self._last_t
        if d == 0 and self._answer_buf is not None:  # the plant sent the step again: our answer was lost
            self.repeats += 1
            self.link.send_bytes(self._answer_buf)
            self._report()
            return False
        if self.sessions == 0:  # the first sample of all
            self.sessions = 1
            return True
        if self._max_step == 0 and 0 < d <= FIRST_STEP_MAX_US:  # the session's second sample: its step
            self._step, self._max_step = d, STEP_TOLERANCE * d
            return True
        self.time_jumps += 1
        ct, n = self._candidate
        # the same step again (a plant in lockstep waiting for our answer) or the next: the same new clock
        n = n + 1 if 0 <= t - ct <= (self._max_step or FIRST_STEP_MAX_US) else 1
        self._candidate = (t, n)
        if n < NEW_SESSION_AFTER:
            self._report()
            return False
        self._new_session(t)
        return True

    def _new_session(self, t: int) -> None:
        """The plant's clock started again (a restarted plant: a vehicle somewhere else, on the ground), or
        jumped ahead and stayed there (samples lost before the plant locked on to us: a backlog that
        overflowed our socket while we started, or a plant that skipped time): either way what we know of
        the vehicle is no longer true."""
        jump = t - self._last_t
        last = self._last_t + self._offset  # our time of the last sample flown: the new session goes on from it
        self._offset = last + (self._step or 1) - t
        self._max_step = self._step = 0
        self._candidate = (0, 0)
        self._answer_buf = None
        self._pending = None
        self.sessions += 1
        self.stack.new_plant_session()
        text = (
            "Simulator restarted" if jump < 0 else f"Simulator clock jumped {jump * 1e-6:.1f} s"
        ) + ": disarmed, estimator and home reset"
        self.fc.say(WARNING, text)
        self.log(f"{text} (plant session {self.sessions}, its t={t * 1e-6:.3f} s)")
        self.drain_events()

    def counts(self) -> str:
        return f"{self.repeats} resent, {self.time_jumps} time jumps, {self.foreign} foreign"

    def _report(self, now: float | None = None) -> None:
        """The link's counters when they changed, at most every REPORT_PERIOD_S of wall time (from the
        paths that count, every 1024 steps and from :meth:`silent`, for the last of a burst)."""
        now = time.monotonic() if now is None else now
        wall, total = self._reported
        counts = self.repeats + self.time_jumps + self.foreign
        if now - wall < REPORT_PERIOD_S or counts == total:
            return
        self._reported = (now, counts)
        text = f"HIL link: {self.counts()}"
        self.fc.say(WARNING if self.time_jumps or self.foreign else INFO, text)
        plant = f"{self.plant[0]}:{self.plant[1]}" if self.plant is not None else "?"
        self.log(
            f"{text} (samples re-sent by the plant answered again; refused: samples off the clock, "
            f"datagrams not from the plant at {plant})"
        )
        self.drain_events()

    # ----------------------------------------------------------- plant silent
    def _back(self, t_usec: int) -> None:
        if self._silence_reported and self.connected:
            self.fc.say(NOTICE, "Simulator back")
        self.connected = True
        self._silence_reported = False
        self.fc.sensor_link_problem = None
        self.log(f"plant connected at t={t_usec * 1e-6:.3f} s")

    def silent(self) -> None:
        """No HIL_SENSOR now. Before the first one, and when the plant has been silent for
        PLANT_SILENT_AFTER s of wall time, keep a 1 Hz wall-clock HEARTBEAT (BOOT or CRITICAL) and
        SYS_STATUS (the plant's sensors unhealthy) going so ground stations see why nothing moves,
        greet the plant (a restarted one learns where we are), refuse to arm; say so once."""
        now = time.monotonic()
        if now - self._reported[0] >= REPORT_PERIOD_S:
            self._report(now)
        if now - self._last_sensor_wall < PLANT_SILENT_AFTER or now - self._last_hello < PLANT_HELLO_PERIOD:
            return
        self._last_hello = now
        self.fc.sensor_link_problem = LINK_LOST
        hb = self.heartbeat()
        hb.system_status = mavlink.MAV_STATE_CRITICAL if self.connected else mavlink.MAV_STATE_BOOT
        self.broadcast(hb)
        if not self._silence_reported:
            self._silence_reported = True
            remote = self.link.remote
            text = (
                f"Simulator silent: no HIL_SENSOR for {PLANT_SILENT_AFTER:.0f} s"
                if self.connected
                else f"Waiting for the simulator on UDP {remote[1] if remote is not None else '?'}"
            )
            self.fc.say(WARNING if self.connected else NOTICE, text)
            self.drain_events()
        if self.sys_status is not None:  # after the notice: its pre-arm check may take a while the first time
            status = self.sys_status()
            status.onboard_control_sensors_health &= ~PLANT_SENSORS
            self.broadcast(status)
        # to the plant, last (the first of these reports is slow): here we are, a restarted plant learns it
        self.link.send(
            mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_TRICOPTER, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0, 3)
        )
