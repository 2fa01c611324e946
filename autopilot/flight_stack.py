"""The flight stack, pure: one sensor sample in, actuator outputs out.

The one per-sample step both the MAVLink node and the headless runs use, in
the order a lockstep answer needs:

1. :meth:`FlightStack.sensor_sample` (the critical path, before the answer):
   failure injection on the sample, the IMU into the estimator, the
   commander and navigator on the estimate at ``TRI_CTRL_RATE`` on the
   plant's clock, the geometric controller; returns the actuator outputs
   after any motor or servo failure (what the plant gets; the motors' report
   of them feeds the motor failure detector).
2. :meth:`FlightStack.after_answer` (while the plant integrates): the
   magnetometer and barometer of the same sample, the GPS fix that came with
   it, and the estimator's deferred work. Their corrections reach the
   estimate of the next sample (PX4's EKF2 fuses on a delayed horizon too).

Samples are objects with HIL_SENSOR's field names and units (a pymavlink
HIL_SENSOR as it arrives, or a :class:`SensorSample` built in-process);
fixes have HIL_GPS's (:class:`GpsSample`). No sockets, files or clocks.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from trisitl_foundation.airframe import Airframe
from trisitl_foundation.hil import (
    FIELDS_ACCEL,
    FIELDS_BARO,
    FIELDS_GYRO,
    FIELDS_MAG,
    battery_reading,
    controls_from_actuators,
)

from autopilot.control.allocation import ActuatorLimits
from autopilot.estimation.baro_calibration import BaroCalibration
from autopilot.commander import Commander
from autopilot.control.controller import AttitudeReference, ControlOutput, Gains, GeometricController, ResolverConfig
from autopilot.control.envelope import envelope_from_params, max_collective_thrust
from autopilot.estimation.estimator import Estimator
from autopilot.system.failure_injection import FailureInjector
from autopilot.missions.mission import MissionStore
from autopilot.system.modes import LandedState
from autopilot.control.outputs import ActuatorSet, OutputMap
from autopilot.system.params import ParamStore


class ActuatorOutputs(NamedTuple):  # made every control step: cheaper to build than a frozen dataclass
    rotor_speeds: tuple[float, float, float]  # rpm
    servo_angle: float  # rad
    armed: bool


STOPPED = ActuatorOutputs((0.0, 0.0, 0.0), 0.0, False)


class SensorSample:
    """One HIL_SENSOR's worth of data in its wire units (time_usec, m/s^2, rad/s, gauss, hPa, m, degC)."""

    __slots__ = (
        "time_usec",
        "fields_updated",
        "xacc",
        "yacc",
        "zacc",
        "xgyro",
        "ygyro",
        "zgyro",
        "xmag",
        "ymag",
        "zmag",
        "abs_pressure",
        "pressure_alt",
        "temperature",
    )

    def __init__(
        self,
        time_usec: int,
        fields_updated: int,
        accel,
        gyro,
        mag,
        abs_pressure: float,
        pressure_alt: float,
        temperature: float,
    ):
        self.time_usec, self.fields_updated = time_usec, fields_updated
        self.xacc, self.yacc, self.zacc = accel
        self.xgyro, self.ygyro, self.zgyro = gyro
        self.xmag, self.ymag, self.zmag = mag
        self.abs_pressure, self.pressure_alt, self.temperature = abs_pressure, pressure_alt, temperature


class GpsSample:
    """One HIL_GPS fix in its wire units (degE7, mm, cm/s, cm, cdeg)."""

    __slots__ = (
        "time_usec",
        "fix_type",
        "lat",
        "lon",
        "alt",
        "eph",
        "epv",
        "vel",
        "vn",
        "ve",
        "vd",
        "cog",
        "satellites_visible",
    )

    def __init__(self, time_usec: int, fix):
        """``fix``: anything with HIL_GPS's field names (a pymavlink HIL_GPS, the plant's GpsFix)."""
        self.time_usec = time_usec
        for name in GpsSample.__slots__[1:]:
            setattr(self, name, getattr(fix, name))


class FlightStack:
    def __init__(
        self,
        airframe: Airframe,
        params: ParamStore,
        estimator: Estimator,
        mission_store: MissionStore | None = None,
        failures: FailureInjector | None = None,
        fence_store: MissionStore | None = None,
        rally_store: MissionStore | None = None,
    ):
        self.af = airframe
        self.params = params
        self.estimator = estimator
        self.failures = failures if failures is not None else FailureInjector()
        self.commander = Commander(
            airframe.weight,
            params,
            mission_store,
            fence_store=fence_store,
            rally_store=rally_store,
            rotor_speed_max=airframe.actuators.rotor_speed_max,
        )
        nav = self.commander.navigator  # the scale of offboard attitude setpoints' thrust
        nav.hover_thrust, nav.g = airframe.weight / max_collective_thrust(airframe), airframe.g
        self.events = self.commander.events
        self.output = STOPPED  # what the controller commands
        self.delivered = STOPPED  # what the actuators get: the output after motor and servo failures
        self.control: ControlOutput | None = None
        self.gps = None  # the last fix as the autopilot sees it (after failures), None while it is off
        self.controller: GeometricController = None  # type: ignore[assignment]  # built by apply_params() in __init__
        self._next_control = -math.inf
        self._last_control_t: float | None = None
        self._was_armed = False
        self._sample = None
        self._fields = 0
        self.last_sample = None  # the last sample and its fields as taken (after failures), for telemetry
        self.last_fields = 0
        self.actuator_set = ActuatorSet()  # Peripheral via Actuator Set 1..6 (DO_SET_ACTUATOR, command or mission item)
        self.output_map = OutputMap(params)  # PWM_MAIN_*: the outputs' functions and PWM limits
        self.baro_cal = BaroCalibration(params)  # CAL_BARO0_OFF, SENS_BAR_AUTOCAL's calibration against the GNSS
        self._built_from: set[str] = set()  # the parameters apply_params read: a change to one rebuilds
        self.apply_params()
        params.subscribe(self._param_changed)

    def _param_changed(self, name: str, value: float) -> None:
        """Any change, whoever made it (the node's PARAM_SET, a file, a test in-process): the
        controller and the navigator's limits are rebuilt when they were built from ``name``, the
        estimator takes the parameters it reads in flight (its ``live_params``).
        Parameters read at every step (most of COM_*, NAV_*, GF_*) need nothing; those that take
        effect at the next start (``ParamDef.reboot``) are left for it."""
        if self.params.definition(name).reboot:
            return
        if name in self._built_from:
            self.apply_params()
        if name in self.estimator.live_params:  # the EKF's noise (EKF2_*_NOISE, TRI_EKF_*): its state kept
            self.estimator.apply_params(self.params)

    def apply_params(self) -> None:
        """(Re)build the controller from the parameters, keeping the integrator; the navigator's limits follow."""
        with self.params.reads() as used:
            self._build()
        self._built_from = used

    def _build(self) -> None:
        p = self.params
        gains = Gains(
            k_x=p["TRI_KX"],
            k_v=p["TRI_KV"],
            k_i=p["TRI_KI"],
            k_R=p["TRI_KR"],
            k_Omega=p["TRI_KOMEGA"],
            chi_max=p["TRI_CHI_MAX"],
            rates_tau=p["TRI_RATES_TAU"],
        )
        resolver = ResolverConfig(
            kind="newton" if p.get_int("TRI_RESOLVER") == 1 else "closed_form",
            exact_model=p.get_int("TRI_ALLOC_MODEL") == 0,
            max_iterations=p.get_int("TRI_NR_ITER"),
        )
        old = self.controller
        self.controller = GeometricController(
            self.af, gains, resolver, ActuatorLimits.from_airframe(self.af), envelope=envelope_from_params(p, self.af)
        )
        if old is not None:
            self.controller.position.chi = old.position.chi
        self.control_period = 1.0 / p["TRI_CTRL_RATE"]
        self.commander.navigator.apply_params()

    def new_plant_session(self) -> None:
        """A restarted simulator: disarm, a fresh estimator (same configuration), no home, no command."""
        self.commander.new_plant_session()
        self.estimator.reset()
        self.controller.reset()
        self.output = STOPPED
        self.control = None
        self.gps = None
        self._sample = None

    # ============================================================ per sample
    def sensor_sample(self, m) -> ActuatorOutputs:
        """The critical path of one sample: what the answer to the plant needs."""
        f = self.failures.sensor_fields(m) if self.failures.active else m.fields_updated
        self._sample, self._fields = m, f
        t = m.time_usec * 1e-6
        if f & FIELDS_ACCEL and f & FIELDS_GYRO:  # the IMU: both or nothing
            self.estimator.update_imu(t, (m.xacc, m.yacc, m.zacc), (m.xgyro, m.ygyro, m.zgyro))
        out = self.control_step(t)
        failures = self.failures
        if out.armed and (failures.motors or failures.servo is not None or self.commander.motor_detector.watching):
            out = failures.actuators(out)
            self.commander.actuator_report(t, self.output.rotor_speeds, out.rotor_speeds)
        self.delivered = out
        return out

    def after_answer(self, gps=None) -> None:
        """The rest of the sample once the answer is out: aiding sensors, the fix that came
        with the sample, the estimator's deferred work."""
        m, f = self._sample, self._fields
        est = self.estimator
        if m is not None:
            t = m.time_usec * 1e-6
            if f & FIELDS_MAG:
                est.update_mag(t, (m.xmag, m.ymag, m.zmag))
            if f & FIELDS_BARO:
                est.update_baro(t, *self.baro_reading(m))
            self.last_sample, self.last_fields = m, f
            self._sample = None
        if gps is not None:
            self.gps_fix(gps)
        est.flush()

    def baro_reading(self, m) -> tuple[float, float]:
        """A sample's barometer (hPa, pressure altitude m) after the calibration's offset (PX4's sensors module
        corrects the pressure before the EKF); the sample's own numbers while the offset is 0."""
        cal = self.baro_cal
        if cal.offset == 0.0:
            cal.pressure = m.abs_pressure * 100.0
            return m.abs_pressure, m.pressure_alt
        return cal.correct(m.abs_pressure)

    def gps_fix(self, m) -> None:
        """A HIL_GPS-like fix: through failure injection into the estimator."""
        if self.failures.active:
            m = self.failures.gps(m)
            if m is None:  # GPS off: nothing reaches the estimator, and GPS_RAW_INT stops (as PX4's does)
                self.gps = None
                return
        self.gps = m
        t, epv = m.time_usec * 1e-6, m.epv * 0.01 if m.epv != 65535 else None
        self.estimator.update_gps(
            t,
            m.lat * 1e-7,
            m.lon * 1e-7,
            m.alt * 1e-3,
            (m.vn * 0.01, m.ve * 0.01, m.vd * 0.01),
            m.fix_type,
            m.eph * 0.01 if m.eph != 65535 else None,
            epv,
        )
        if not self.baro_cal.done:  # once per start (SENS_BAR_AUTOCAL): the baro's offset against this altitude
            on_ground = self.commander.land_detector.state is LandedState.ON_GROUND
            if self.baro_cal.gnss(t, m.alt * 1e-3, epv, m.fix_type, on_ground) is not None:
                self.estimator.baro_reset()  # as EKF2 on a changed calibration: its baro offset starts again

    def battery_status(self, m) -> None:
        """The plant's BATTERY_STATUS (10 Hz) into the commander's battery estimate."""
        reading: tuple[float, float, float | None, float | None] | None  # (None: the pack reads disconnected)
        reading = battery_reading(m)
        if self.failures.battery_failure is not None:
            reading = self.failures.battery(reading, self.commander.params)
            if reading is None:  # the pack reads disconnected: no report at all
                return
        self.commander.battery_report(*reading)

    def ground_truth(self, m) -> None:
        """A HIL_STATE_QUATERNION-like sample into the estimator (the ground-truth estimator uses it)."""
        self.estimator.update_ground_truth(
            m.time_usec * 1e-6,
            tuple(m.attitude_quaternion),
            (m.rollspeed, m.pitchspeed, m.yawspeed),
            m.lat * 1e-7,
            m.lon * 1e-7,
            m.alt * 1e-3,
            (m.vx * 0.01, m.vy * 0.01, m.vz * 0.01),
        )

    def output_pwm(self) -> list[int]:
        """The PWM (us) of every output (PWM_MAIN 1..8) as PX4's output module reports it: the rotors and the
        servo as delivered (after motor and servo failures), the peripherals from the actuator set."""
        out = self.delivered
        controls = controls_from_actuators(self.af, out.rotor_speeds, out.servo_angle)
        return self.output_map.pwm(controls, out.armed, self.commander.terminated, self.actuator_set)

    # ========================================================== control step
    def control_step(self, t: float) -> ActuatorOutputs:
        """Commander, navigator and controller on the estimate at ``t``; the controller runs at
        TRI_CTRL_RATE on this clock and its command is held in between."""
        c = self.commander
        e = self.estimator.estimate(t)
        c.observe(t, e, self.estimator.origin)
        if not c.armed:
            self._was_armed = False
            self.output = STOPPED
            return STOPPED
        if not self._was_armed:  # just armed: a fresh integrator, the output functions as set now
            self._was_armed = True
            self.controller.reset()
            self.output_map.latch()
        if t + 1e-9 < self._next_control:
            return self.output
        dt = self.control_period if self._last_control_t is None else min(t - self._last_control_t, 0.1)
        if dt <= 0.0:
            dt = self.control_period
        self._last_control_t = t
        self._next_control = max(self._next_control + self.control_period, t + 0.5 * self.control_period)
        ref = c.step(e, dt, self.control.thrust if self.control is not None else None)
        requests = c.mission.actuator_requests
        while requests:  # DO_SET_ACTUATOR mission items reached in this step, in order
            self.actuator_set.command(requests.pop(0))
        if not c.armed:
            self.output = STOPPED
            return STOPPED
        if ref is None:
            if e is not None:  # on the ground: idle, ready to lift off
                wmin = self.af.actuators.rotor_speed_min
                self.output = ActuatorOutputs((wmin, wmin, wmin), 0.0, True)
                self.controller.reset()
                self.control = None
            return self.output  # no estimate: nothing to fly on, hold the last command
        # the estimate has the four fields of a VehicleState (position, velocity, R, angular_velocity):
        # handed over as it is, not copied into one every step
        landed = c.land_detector.state
        near_ground = landed is LandedState.TAKEOFF or landed is LandedState.LANDING  # MPC_TILTMAX_LND
        if isinstance(ref, AttitudeReference):  # an offboard attitude / body-rate setpoint: no position loop
            out = self.controller.update_attitude(e, ref, dt, near_ground)  # type: ignore[arg-type]  # (as below)
        else:
            out = self.controller.update(e, ref, dt, near_ground)  # type: ignore[arg-type]  # a reference only with an estimate
        self.control = out
        a = out.allocation
        self.output = ActuatorOutputs(a.rotor_speeds, a.servo_angle, True)
        return self.output
