"""``trisitl plant``: the plant process, a thin MAVLink/UDP shell around the pure physics.

Split in two so the step logic can be tested and timed without sockets:

- :class:`PlantCore` (no sockets, no clock): the plant, the sensors and the
  messages of the current step; ``apply_controls`` and ``advance``.
- :class:`PlantBridge`: a :class:`~trisitl_foundation.mavlink_io.UdpLink` on
  ``bind:(4560 + instance)``, the lockstep/free-run loop and pacing.

Wire behaviour (PX4 lockstep, ``docs/sitl.md``, "The HIL link"):

- Pairing: the HIL link is a pair, not an open port. Until an autopilot
  answers, the sensor stream goes to the sender of the latest HEARTBEAT (the
  first valid MAVLink datagram before that); the first sender of
  HIL_ACTUATOR_CONTROLS becomes the paired autopilot (``--autopilot
  HOST:PORT``: that address only, from the start). Once paired, controls
  and HEARTBEATs from anyone else are refused and counted (``foreign``),
  never flown and never a reason to redirect the stream; only when the
  paired autopilot has been silent for ``SILENCE_S`` (a restarted
  autopilot comes back on a new port) may another one pair, unless pinned.
  Until then the physics free-runs at real time; before anyone is heard
  it does not run at all (the clock holds at its first step, so a
  restarted plant's first sample is always older than the last one the
  autopilot flew: a new session).
- Each step goes out as TWO datagrams: the sample, [HIL_GPS at ``--gps-rate``],
  [BATTERY_STATUS at 10 Hz with a battery], HIL_SENSOR, which triggers the
  autopilot's iteration, and then the ground truth, HIL_STATE_QUATERNION of
  the same ``time_usec``, built and packed while the autopilot answers (an
  EKF autopilot does not wait for it; a ground-truth one flies the sample
  when its truth has come). HIL_SENSOR carries accel, gyro, mag and baro
  every step (``fields_updated`` says what is fresh if mag/baro are ever
  decimated to PX4's 100/50 Hz). A re-sent step re-sends both.
- Sensors: ideal (``--sensor-noise off``, the default) or with the error
  models of ``sitl_plant.sensors.NoiseConfig`` (``default``: data-sheet
  values, or a TOML file), seeded by ``--seed``. The readings of a step are
  made once (a re-sent step carries the same numbers) and every step, sent or
  not, so a seed gives the same samples whenever the autopilot connects.
  HIL_STATE_QUATERNION is always the noise-free truth.
- ``time_usec`` = 1 s + step * round(1e6 / rate) us: integer, never wall time.
- Lockstep starts with the first HIL_ACTUATOR_CONTROLS. Then each step waits
  for the answer to the HIL_SENSOR just sent: a HIL_ACTUATOR_CONTROLS whose
  ``time_usec`` is that HIL_SENSOR's (PX4 stamps it with the lockstep
  clock), or 0. Anything else is not flown: an answer to an earlier step is
  ``stale`` (late, or a re-sent step answered twice), any other time (ahead
  of the step, or before any step sent to this autopilot) a ``time jump``;
  both are counted.
- Loss: no answer within ``RESEND_STEPS`` step periods of wall time (at the
  pacing speed, at least ``RESEND_MIN_S``): the step is sent again (a lost
  datagram either way; the autopilot answers a repeated step with the
  answer it gave). After ``SILENCE_S`` without an answer: one line on
  stderr, and the step is re-sent every ``RESEND_SILENT_S`` until it is
  answered (a stalled or restarted autopilot); the physics never advances
  unanswered once in lockstep, so a stall cannot change the flight. One
  line when it resumes; re-sends are reported at most every
  ``LOSS_REPORT_S`` and in the summary.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time

from trisitl_foundation import compiled, cpu, lifetime
from trisitl_foundation.airframe import Airframe, AirframeError, load_airframe
from trisitl_foundation.hil import (
    BATTERY_RATE,
    DEFAULT_HOME,
    PLANT_COMPONENT_ID,
    SENSOR_FIELDS,
    actuators_from_controls,
    battery_status,
    parse_home,
    ports_for,
)
from trisitl_foundation.mavlink_io import PeerWait, UdpLink, mavlink
from trisitl_foundation.view_wire import ViewPublisher, encode as view_datagram, geometry_of, truth_port

from sitl_plant.actuators import ActuatorCommand
from sitl_plant.battery import BatteryConfig
from sitl_plant.dynamics import Plant, PlantConfig, RigidBodyState
from sitl_plant.sensors import NoiseConfig, NoiseConfigError, SensorModel, clamp_int, noise_config
from sitl_plant.wind import TurbulenceConfig
from sitl_plant.options import (
    _non_negative,
    _positive,
    add_battery_arguments,
    add_wind_arguments,
    battery_config,
    wind_settings,
    wind_summary,
    with_drag,
)

EPOCH_USEC = 1_000_000  # time_usec of the first step: fixed, non-zero (0 reads as "unset" to some consumers)
SILENCE_S = 1.0  # wall seconds without an answer before the plant says so (and another autopilot may pair)
RESEND_STEPS = 2  # step periods (of wall time, at the pacing speed) without an answer before the step is re-sent
RESEND_MIN_S = 0.005  # ... but at least this long (at --speed max a step period is no time at all)
RESEND_SILENT_S = 0.25  # re-send period once the autopilot is silent
LOSS_REPORT_S = 10.0  # wall seconds between two lines about re-sends
MAX_LAG_S = 0.1  # pacing: when this far behind the target wall time, re-anchor instead of bursting to catch up

_MG = 1000.0 / 9.80665  # m/s^2 -> milli-g
_HIL_ACTUATOR_CONTROLS = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
_UNKNOWN = mavlink.MAVLink_unknown


class PlantCore:
    """The socket-free step: messages for the current state, controls in, one physics step."""

    def __init__(
        self,
        airframe: Airframe,
        home=DEFAULT_HOME,
        rate: float = 250.0,
        gps_rate: float = 10.0,
        ideal_actuators: bool = False,
        state: RigidBodyState | None = None,
        seed: int | None = None,
        noise: NoiseConfig | str | None = None,
        wind=(0.0, 0.0, 0.0),
        turbulence: TurbulenceConfig | None = None,
        gusts: tuple = (),
        battery: BatteryConfig | None = None,
    ):
        if not (rate > 0.0 and math.isfinite(rate)) or not (0.0 < gps_rate <= rate):
            raise ValueError(f"need 0 < gps rate <= rate, got rate {rate}, gps rate {gps_rate}")
        self.af = airframe
        self.dt_us = round(1e6 / rate)  # whole microseconds: time_usec is an integer
        if self.dt_us < 1:
            raise ValueError(f"rate {rate} Hz is above 1 MHz")
        self.dt = self.dt_us * 1e-6
        self.gps_period_us = round(1e6 / gps_rate)
        self.plant = Plant(
            airframe,
            PlantConfig(
                dt=self.dt,
                ideal_actuators=ideal_actuators,
                wind=tuple(wind),
                turbulence=turbulence,
                gusts=tuple(gusts),
                battery=battery,
            ),
            state,
        )
        self.battery = self.plant.battery  # None: no BATTERY_STATUS
        self.battery_every = max(1, round(rate / BATTERY_RATE))  # steps between BATTERY_STATUS
        self.sensors = SensorModel(home, seed=seed, noise=noise, rate=rate, gps_rate=gps_rate)  # noise None: off
        self.step_index = 0
        self.time_usec = EPOCH_USEC
        self.cmd = ActuatorCommand.stopped()
        self._wire = None  # the reused HIL_STATE_QUATERNION and HIL_SENSOR of wire_sample and wire_truth
        self._readings = None  # the readings wire_sample made (wire_truth's)

    def gps_due(self) -> bool:
        """GPS at its own rate, as a pure function of the step (deterministic)."""
        return self.sensors.gps_due(self.step_index)

    def readings(self):
        """Numbers of this step's messages (no pymavlink): (out, geo, accel, gyro, mag, baro, gps or None).

        ``geo`` is the true position (for the ground truth); the sensor values
        come from :meth:`SensorModel.read`, the same call an in-process harness
        makes, so both get the same noise."""
        out = self.plant.outputs()
        return (out, *self.sensors.read(out, self.step_index))

    def messages(self, readings=None) -> list:
        """[HIL_GPS], HIL_STATE_QUATERNION, [BATTERY_STATUS], HIL_SENSOR for the current state (new message
        objects)."""
        readings = readings or self.readings()
        sq, se = _state_and_sensor()
        self._fill_truth(readings, sq)
        return _one_datagram(self._fill_sample(readings, se), readings, sq)

    def wire_messages(self) -> list:
        """:meth:`messages` for one datagram (an in-process harness): the same numbers, written into the same
        two message objects every step (building them is a third of their cost). Valid until the next call."""
        return _one_datagram(self.wire_sample(), self._readings, self.wire_truth())

    def wire_sample(self) -> list:
        """The step's sample, what the autopilot answers: [HIL_GPS], [BATTERY_STATUS], HIL_SENSOR (reused
        message objects, valid until the next call). The socket loop sends it alone, first, and the ground
        truth (:meth:`wire_truth`) after it, while the autopilot works (docs/sitl.md, "The HIL link")."""
        wire = self._wire
        if wire is None:
            wire = self._wire = _state_and_sensor()
        self._readings = readings = self.readings()
        return self._fill_sample(readings, wire[1])

    def wire_truth(self):
        """The step's HIL_STATE_QUATERNION (the reused object), of the readings :meth:`wire_sample` made."""
        sq = self._wire[0]
        self._fill_truth(self._readings, sq)
        return sq

    def _fill_sample(self, readings, se) -> list:
        _out, _geo, acc, gyro, mag, baro, gps = readings
        t = self.time_usec
        msgs = []
        if gps is not None:
            msgs.append(
                mavlink.MAVLink_hil_gps_message(
                    t,
                    gps.fix_type,
                    gps.lat,
                    gps.lon,
                    gps.alt,
                    gps.eph,
                    gps.epv,
                    gps.vel,
                    gps.vn,
                    gps.ve,
                    gps.vd,
                    gps.cog,
                    gps.satellites_visible,
                )
            )
        se.time_usec = t
        se.xacc, se.yacc, se.zacc = acc[0], acc[1], acc[2]
        se.xgyro, se.ygyro, se.zgyro = gyro[0], gyro[1], gyro[2]
        se.xmag, se.ymag, se.zmag = mag[0], mag[1], mag[2]
        se.abs_pressure, se.diff_pressure, se.pressure_alt, se.temperature = baro[0], 0.0, baro[2], baro[1]
        se.fields_updated = SENSOR_FIELDS
        if self.battery is not None and self.step_index % self.battery_every == 0:
            msgs.append(battery_message(self.battery))
        msgs.append(se)
        return msgs

    def _fill_truth(self, readings, sq) -> None:
        out, geo = readings[0], readings[1]
        st = out.state
        vn, ve, vd = st.velocity
        R = out.R
        ax, ay, az = out.acceleration
        wn, we, wd = self.plant.wind  # airspeed: the speed through the air (the ground speed in still air)
        an, ae, ad = vn - wn, ve - we, vd - wd
        speed = clamp_int(100.0 * math.sqrt(an * an + ae * ae + ad * ad), 0, 65535)
        w = st.angular_velocity  # the truth, not the gyro: ground truth stays noise-free
        sq.time_usec = self.time_usec
        sq.attitude_quaternion = st.quaternion
        sq.rollspeed, sq.pitchspeed, sq.yawspeed = w[0], w[1], w[2]
        sq.lat = clamp_int(geo[0] * 1e7, -900000000, 900000000)
        sq.lon = clamp_int(geo[1] * 1e7, -1800000000, 1800000000)
        sq.alt = clamp_int(geo[2] * 1000.0, -(2**31), 2**31 - 1)
        sq.vx = clamp_int(vn * 100.0, -32767, 32767)
        sq.vy = clamp_int(ve * 100.0, -32767, 32767)
        sq.vz = clamp_int(vd * 100.0, -32767, 32767)
        sq.ind_airspeed = sq.true_airspeed = speed
        # kinematic acceleration in body axes (as PX4's Gazebo bridge sends), mG
        sq.xacc = clamp_int((R[0][0] * ax + R[1][0] * ay + R[2][0] * az) * _MG, -32767, 32767)
        sq.yacc = clamp_int((R[0][1] * ax + R[1][1] * ay + R[2][1] * az) * _MG, -32767, 32767)
        sq.zacc = clamp_int((R[0][2] * ax + R[1][2] * ay + R[2][2] * az) * _MG, -32767, 32767)

    def apply_controls(self, controls) -> None:
        """HIL_ACTUATOR_CONTROLS.controls -> actuator command, held until the next one (ZOH)."""
        speeds, alpha = actuators_from_controls(self.af, controls)
        self.cmd = ActuatorCommand(speeds, alpha)

    def advance(self) -> None:
        s = self.sensors
        if s.noisy and s.last_step != self.step_index:
            self.readings()  # unsent steps too: the noise processes move on every step (reproducible per seed)
        self.plant.step(self.cmd)
        self.step_index += 1
        self.time_usec += self.dt_us

    @property
    def sim_seconds(self) -> float:
        return self.step_index * self.dt


def battery_message(b):
    """BATTERY_STATUS of the pack ``b`` (a :class:`sitl_plant.battery.Battery`) now (trisitl_foundation/hil.py,
    "Battery")."""
    return battery_status(b.voltage, b.current, b.consumed, b.energy, b.soc, b.spec.cells)


def _one_datagram(sample: list, readings, truth) -> list:
    """The sample's messages with the truth where one datagram has it: after the GPS fix, before the rest."""
    sample.insert(1 if readings[6] is not None else 0, truth)
    return sample


def _state_and_sensor():
    """A new HIL_STATE_QUATERNION and HIL_SENSOR for :meth:`PlantCore._fill` to write into."""
    sq = mavlink.MAVLink_hil_state_quaternion_message(
        0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
    )
    se = mavlink.MAVLink_hil_sensor_message(
        0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, SENSOR_FIELDS
    )
    return sq, se


_ANSWERED, _TIMEOUT, _STOPPED = 1, 2, 3


class PlantBridge:
    """The plant process: :class:`PlantCore` + a UDP link + the lockstep loop."""

    def __init__(
        self,
        core: PlantCore,
        instance: int = 0,
        bind: str = "127.0.0.1",
        speed: float = 1.0,
        duration: float | None = None,
        quiet: bool = False,
        out=None,
        err=None,
        busy_poll: bool = False,
        autopilot: tuple[str, int] | None = None,
        view_port: int | None = None,
    ):
        if not speed > 0.0:
            raise ValueError(f"speed must be > 0 or max, got {speed}")
        self.core = core
        self.ports = ports_for(instance)
        self.speed = speed  # math.inf: never sleep
        self.duration_steps = None if duration is None else max(0, math.ceil(duration / core.dt - 1e-9))
        self.quiet = quiet
        self.out = out or sys.stdout
        self.err = err or sys.stderr
        self.link = UdpLink(
            (bind, self.ports.plant), None, self.ports.system_id, PLANT_COMPONENT_ID, remember_peers=False
        )
        self._peer_wait = PeerWait([self.link.sock], busy=busy_poll)
        self.peer = autopilot  # where the sensor stream goes: the autopilot's address
        self.pinned = autopilot is not None  # --autopilot: pair with that address only
        self.paired = False  # the peer has answered: nobody else is heard (until it falls silent)
        self.lockstep = False  # answers are being waited for
        self.silent = False  # lockstep was lost to a silent autopilot
        self.answered = False  # the HIL_SENSOR just sent has been answered
        self.stale_answers = 0  # answers one step old (a re-sent step answered twice): not flown
        self.time_jumps = 0  # answers stamped ahead of the step or older than one step: not flown
        self.foreign = 0  # datagrams from a sender other than the paired autopilot: refused
        self.resends = 0  # steps sent again for want of an answer
        self.pairings = 0  # autopilots paired with (a restarted one pairs again)
        self.answers = 0
        self.unknown_messages = 0
        self._since = 0  # time_usec from which an answer is one to a step sent to this peer
        self._resend_after = max(RESEND_STEPS * core.dt / speed, RESEND_MIN_S)
        self._loss_reported = (-math.inf, 0)  # (wall, resends) of the last line about re-sends
        self._stop = False
        self._anchor = (0.0, 0, 1.0)  # (wall, step, speed) the pacing counts from
        self.lockstep_from: tuple[float, int] | None = None  # (monotonic wall, step) when lockstep began
        # the truth to a 3-D viewer at a fixed wall-clock rate (trisitl_foundation/view_wire.py): to the
        # instance's truth port unless --truth-port says another (0: none)
        view_port = truth_port(instance) if view_port is None else view_port
        self.view = None if not view_port else ViewPublisher(view_port)
        self._geometry = geometry_of(core.af)

    def publish_view(self) -> None:
        """One truth datagram to the viewer (wall-clock paced by the caller; never blocks)."""
        view = self.view
        if view is None:
            return
        core = self.core
        out = core.plant.outputs()
        st = out.state
        b = core.battery
        view.send(
            view_datagram(
                self.ports.system_id,
                self.ports.instance,
                core.sim_seconds,
                core.step_index,
                self.speed,
                st.position,
                st.velocity,
                st.quaternion,
                out.rotor_speeds,
                out.servo_angle,
                out.on_ground,
                self._geometry,
                None if b is None else (b.voltage, b.soc),
                core.sensors.home,
                core.time_usec,
            )
        )

    # ----------------------------------------------------------- messages in
    def _handle(self, msg, addr) -> None:
        if isinstance(msg, _UNKNOWN):  # pymavlink passes unknown ids through as messages: ignore, count
            self.unknown_messages += 1
            return
        if addr != self.peer and not self._take_peer(msg, addr):
            self.foreign += 1
            return
        if msg.get_msgId() != _HIL_ACTUATOR_CONTROLS:  # not msg.id: a field of that name shadows it in some messages
            return  # HEARTBEAT and anything else: only the address matters
        ts, now = msg.time_usec, self.core.time_usec
        if ts != now and ts != 0:
            if self.lockstep or not self._since <= ts < now:  # free-run: an answer to any step sent to it
                if self._since <= ts < now:  # late: an answer to a step answered already (a re-sent one)
                    self.stale_answers += 1
                else:
                    self.time_jumps += 1
                return
        if not self.paired:
            self.paired = True
            self.pairings += 1
        self.answers += 1
        self.core.apply_controls(msg.controls)
        self.answered = True

    def _take_peer(self, msg, addr) -> bool:
        """A datagram from someone other than the peer: does it become the peer? Before the pairing the
        latest HEARTBEAT's sender (or the first valid datagram's) gets the stream; once paired, only when
        the paired autopilot has fallen silent (a restarted one), never when pinned by ``--autopilot``."""
        if self.pinned or (self.paired and not self.silent):
            return False
        if self.peer is not None and msg.get_msgId() not in (_HEARTBEAT, _HIL_ACTUATOR_CONTROLS):
            return False
        if self.paired:
            self._say(
                f"plant: autopilot {addr[0]}:{addr[1]} takes over from the silent {self.peer[0]}:{self.peer[1]}",  # type: ignore[index]  # paired: a peer
                err=True,
            )
        self.peer, self.paired, self._since = addr, False, self.core.time_usec
        return True

    def _drain(self) -> None:
        for msg, addr in self.link.poll():
            self._handle(msg, addr)

    # --------------------------------------------------------------- pacing
    def _reanchor(self, speed: float, now: float | None = None) -> None:
        self._anchor = (time.monotonic() if now is None else now, self.core.step_index, speed)

    def _target(self, step: int) -> float:
        """Wall time (monotonic) at which ``step`` is due; -inf at speed max."""
        wall, s0, speed = self._anchor
        if speed == math.inf:
            return -math.inf
        return wall + (step - s0) * self.core.dt / speed

    def _catch_up_limit(self, target: float, now: float) -> None:
        if now - target > MAX_LAG_S:  # far behind (slow autopilot, stalled machine): do not burst
            self._reanchor(self._anchor[2], now)

    def _sleep_until(self, target: float) -> None:
        while not self._stop:
            rest = target - time.monotonic()
            if rest <= 0.0:
                return
            time.sleep(min(rest, 0.05))

    # ----------------------------------------------------------------- waits
    def _await_answer(self, timeout: float) -> int:
        """Lockstep: wait for the answer to the HIL_SENSOR just sent, at most ``timeout`` s of wall time.
        At max speed a short adaptive spin, then a blocking wait (:class:`PeerWait`); paced, blocking."""
        deadline = time.monotonic() + timeout
        poll, handle, mono = self.link.poll, self._handle, time.monotonic
        wait = self._peer_wait.wait if self.speed == math.inf else self.link.wait
        while True:
            rest = deadline - mono()
            if wait(min(rest, 0.02)):
                for msg, addr in poll(None, 1):  # one datagram at a time: the answer comes alone
                    handle(msg, addr)
            if self.answered:
                return _ANSWERED
            if self._stop:
                return _STOPPED
            if rest <= 0.0:
                return _TIMEOUT

    def _free_wait(self, target: float) -> bool:
        """Free-run: wait for the real-time step, reading the socket; True when an answer (re)starts lockstep."""
        while not self._stop:
            rest = target - time.monotonic()
            if self.link.wait(min(max(rest, 0.0), 0.02)):
                self._drain()
                if self.answered:
                    return True
            if rest <= 0.0:
                return False
        return False

    # ------------------------------------------------------------- the loop
    def _say(self, text: str, err: bool = False) -> None:
        try:
            if err:
                print(text, file=self.err, flush=True)
            elif not self.quiet:
                print(text, file=self.out, flush=True)
        except OSError:  # a closed pipe (the launcher went away) must not stop the simulation
            pass

    def request_stop(self, *_args) -> None:
        self._stop = True

    def run(self) -> int:
        core, link = self.core, self.link
        # numba's import and the kernels' load while the autopilot starts, not at the first sample it asks for
        compiled.in_background(core.plant.load_kernels)
        wall0 = time.monotonic()
        self._reanchor(1.0, wall0)
        self._say(
            f"plant: instance {self.ports.instance} on udp {link.local[0]}:{link.local[1]}, "
            f"{1.0 / core.dt:g} Hz, speed {'max' if self.speed == math.inf else f'{self.speed:g}'}; "
            f"waiting for the autopilot"
        )
        pack, send = link.pack, link.send_bytes
        view = self.view
        datagram = truth = None  # the current step's two datagrams, kept for a re-send
        unanswered_since = None  # wall time of the first send of the current step, while it waits for an answer
        try:
            while not self._stop:
                if self.duration_steps is not None and core.step_index >= self.duration_steps:
                    break
                peer = self.peer
                if peer is None:
                    # nobody to send to yet: the clock holds at the first step (as a lockstep simulator waits
                    # for its autopilot), so a restarted plant's first sample always reads as a restart
                    if link.wait(0.02):
                        self._drain()
                    if self.peer is not None:
                        self._reanchor(1.0)
                    continue
                self.answered = False
                if unanswered_since is None:
                    # the sample first, the ground truth after it, built while the autopilot answers
                    datagram = b"".join([pack(m) for m in core.wire_sample()])
                    send(datagram, peer)
                    truth = pack(core.wire_truth())
                else:
                    send(datagram, peer)  # type: ignore[arg-type]  # unanswered: the sample sent before
                send(truth, peer)  # type: ignore[arg-type]  # (as above)
                if view is not None and view.due(time.monotonic()):
                    self.publish_view()  # while the autopilot computes its answer (after the step, it would delay it)
                if self.lockstep:
                    r = self._await_answer(RESEND_SILENT_S if self.silent else self._resend_after)
                    if r == _STOPPED:
                        break
                    if r == _TIMEOUT:
                        # hold the lockstep (a lost datagram, a stalled or restarting autopilot must not change
                        # the flight): send this step again; after SILENCE_S say so once
                        now = time.monotonic()
                        if unanswered_since is None:
                            unanswered_since = now
                        self.resends += 1
                        if not self.silent and now - unanswered_since >= SILENCE_S:
                            self.silent = True
                            self._say(
                                f"plant: autopilot silent for {SILENCE_S:g} s at t={core.sim_seconds:.3f} s; "
                                f"holding lockstep, re-sending HIL_SENSOR every {RESEND_SILENT_S:g} s",
                                err=True,
                            )
                        self._report_loss(now)
                        continue
                    else:
                        unanswered_since = None
                        if self.silent:
                            self.silent = False
                            self._say(f"plant: lockstep resumed at t={core.sim_seconds:.3f} s", err=True)
                            self._reanchor(self.speed)
                        target = self._target(core.step_index + 1)
                        if target > -math.inf:
                            now = time.monotonic()
                            if target > now:
                                self._sleep_until(target)
                            else:
                                self._catch_up_limit(target, now)
                else:
                    target = self._target(core.step_index + 1)
                    self._catch_up_limit(target, time.monotonic())
                    if self._free_wait(self._target(core.step_index + 1)):
                        unanswered_since = None
                        if self.silent:
                            self._say(f"plant: lockstep resumed at t={core.sim_seconds:.3f} s", err=True)
                        else:
                            self._say(
                                f"plant: lockstep with {self.peer[0]}:{self.peer[1]} "  # type: ignore[index]  # an answer: a peer
                                f"from t={core.sim_seconds:.3f} s"
                            )
                        if not self.lockstep:
                            self.lockstep_from = (time.monotonic(), core.step_index)
                        self.lockstep, self.silent = True, False
                        self._reanchor(self.speed)
                if self._stop:
                    break
                core.advance()
        finally:
            link.close()
            self._peer_wait.close()
            if view is not None:
                view.close()
        end = time.monotonic()
        wall = end - wall0
        sim = core.sim_seconds
        lock = ""
        if self.lockstep_from is not None:
            lw, ls = end - self.lockstep_from[0], (core.step_index - self.lockstep_from[1]) * core.dt
            lock = f" (in lockstep {ls:.3f} s in {lw:.3f} s, {ls / lw if lw > 0 else 0.0:.2f}x)"
        self._say(
            f"plant: {sim:.3f} s simulated in {wall:.3f} s wall ({sim / wall if wall > 0 else 0.0:.2f}x){lock}, "
            f"{link.bad_datagrams} datagrams dropped, {self.unknown_messages} unknown messages ignored, "
            f"{self.link_counts()}; waits {self._peer_wait.spun} spun, {self._peer_wait.blocked} blocked, "
            f"contended {self._peer_wait.contended} of {self._peer_wait.looks} looks"
        )
        return 0

    def link_counts(self) -> str:
        """The HIL link's loss and refusal counters, one phrase (the summary's and the loss reports')."""
        return (
            f"{self.resends} re-sends, {self.stale_answers} stale answers, {self.time_jumps} time jumps refused, "
            f"{self.foreign} foreign datagrams refused"
        )

    def _report_loss(self, now: float) -> None:
        """At most every LOSS_REPORT_S of wall time, when steps had to be sent again: one line."""
        wall, resends = self._loss_reported
        if now - wall >= LOSS_REPORT_S:
            self._loss_reported = (now, self.resends)
            self._say(
                f"plant: HIL link at t={self.core.sim_seconds:.3f} s: {self.resends - resends} re-sends since "
                f"the last report; {self.link_counts()}",
                err=True,
            )

    def progress(self, *_args) -> None:
        """One line: the step count, the simulated time and the monotonic wall clock (SIGUSR1; the fleet
        benchmark reads the plant's own count from it, trisitl/bench/fleet_speed.py)."""
        core = self.core
        self._say(
            f"plant: progress step {core.step_index} sim {core.sim_seconds:.6f} "
            f"wall {time.monotonic():.6f} lockstep {int(self.lockstep)}",
            err=True,
        )


# ------------------------------------------------------------------ command line
def _speed(text: str) -> float:
    if text.strip().lower() == "max":
        return math.inf
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"speed must be a number or 'max', got {text!r}") from None
    if not (v > 0.0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"speed must be > 0, got {text!r}")
    return v


def _home(text: str):
    try:
        return parse_home(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _address(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not sep or not host or not 0 < number < 65536:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host, number


def _sensor_noise(text: str) -> NoiseConfig:
    try:
        return noise_config(text)
    except NoiseConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``trisitl plant`` options (trisitl/cli.py adds them to its subcommand)."""
    p.add_argument(
        "--instance", type=int, default=0, metavar="N", help="vehicle instance: plant UDP port 4560+N (default 0)"
    )
    p.add_argument(
        "--airframe",
        metavar="FILE",
        default=None,
        help="airframe description (TOML); default: the paper's vehicle shipped with trisitl",
    )
    p.add_argument(
        "--speed",
        type=_speed,
        default=1.0,
        metavar="FACTOR|max",
        help="simulated time per wall time in lockstep (default 1 = real time; max = no sleeping)",
    )
    p.add_argument(
        "--home",
        type=_home,
        default=DEFAULT_HOME,
        metavar="LAT,LON,ALT",
        help="home: deg, deg, m AMSL (default PX4's Zurich %s); write --home=LAT,... when LAT < 0"
        % ",".join(f"{v:g}" for v in DEFAULT_HOME),
    )
    p.add_argument(
        "--rate",
        type=_positive,
        default=250.0,
        metavar="HZ",
        help="sensor rate; the physics step is 1/rate (default 250)",
    )
    p.add_argument("--gps-rate", type=_positive, default=10.0, metavar="HZ", help="HIL_GPS rate (default 10)")
    p.add_argument("--ideal-actuators", action="store_true", help="no motor lag or servo slew (the paper's model)")
    p.add_argument(
        "--sensor-noise",
        type=_sensor_noise,
        default="off",
        metavar="off|default|m9n|FILE",
        help="sensor error models: off = ideal sensors (default here; trisitl run passes its preset's), "
        "default = data-sheet values with an RTK GPS, m9n = the same with a standard GPS "
        "(docs/sensors.md), or a TOML file (sitl_plant/noise_default.toml shows every key)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        metavar="N",
        help="seed of the sensor noise and, unless --wind-seed, of the turbulence (default 0): "
        "the same seed gives the same samples",
    )
    add_wind_arguments(p)
    add_battery_arguments(p)
    p.add_argument("--bind", default="127.0.0.1", metavar="ADDR", help="address to listen on (default 127.0.0.1)")
    p.add_argument(
        "--autopilot",
        type=_address,
        default=None,
        metavar="HOST:PORT",
        help="pair with the autopilot at this address only (its plant link's own end, `trisitl autopilot "
        "--hil-port`); default: the first autopilot that answers, and the next one once it falls silent",
    )
    p.add_argument(
        "--duration",
        type=_non_negative,
        default=None,
        metavar="S",
        help="stop after S simulated seconds (default: run until SIGINT/SIGTERM)",
    )
    p.add_argument("--quiet", action="store_true", help="no start-up and summary lines")
    p.add_argument(
        "--truth-port",
        type=int,
        default=None,
        metavar="PORT",
        help="where the truth goes for a 3-D viewer, 30 datagrams a wall second (default UDP "
        "127.0.0.1:19570+instance; 0: nowhere; docs/view.md)",
    )
    p.add_argument(
        "--busy-poll",
        action="store_true",
        help="at max speed, spin on the socket while waiting for the autopilot, never block (by default "
        "a short adaptive spin, then a blocking wait: pairs sharing the cores do not starve each other)",
    )
    cpu.add_cpu_argument(p)
    lifetime.add_exit_with_argument(p, "the plant")


def run(args: argparse.Namespace) -> int:
    """Run the plant process from parsed options; 0 on a clean stop."""
    airframe = with_drag(load_airframe(args.airframe), args)  # AirframeError: the caller reports it
    try:
        if getattr(args, "cpu", None) is not None:
            cpu.pin(args.cpu)
        noise = noise_config(getattr(args, "sensor_noise", None))
        mean, turbulence, gusts = wind_settings(args, getattr(args, "seed", 0))
        battery = battery_config(airframe, args)
        core = PlantCore(
            airframe,
            args.home,
            args.rate,
            args.gps_rate,
            args.ideal_actuators,
            seed=getattr(args, "seed", 0),
            noise=noise,
            wind=mean,
            turbulence=turbulence,
            gusts=gusts,
            battery=battery,
        )
        bridge = PlantBridge(
            core,
            args.instance,
            args.bind,
            args.speed,
            args.duration,
            args.quiet,
            busy_poll=getattr(args, "busy_poll", False),
            autopilot=getattr(args, "autopilot", None),
            view_port=getattr(args, "truth_port", None),
        )
    except (ValueError, OSError) as exc:
        print(f"plant: error: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, ValueError) else 1
    if core.sensors.noisy:
        bridge._say(f"plant: sensor noise {noise.name}, seed {core.sensors.seed}")
    if battery is not None:
        b = battery.spec
        bridge._say(
            f"plant: battery {b.cells}S {b.capacity * 1e3:.0f} mAh, drain x{battery.drain:g}"
            + (f", stops at {battery.min_level:.0%}" if battery.min_level > 0.0 else "")
        )
    moving = wind_summary(mean, turbulence, gusts)
    if moving:
        bridge._say(f"plant: {moving}")
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            previous[sig] = signal.signal(sig, bridge.request_stop)
        except ValueError:  # not the main thread: the caller stops it with request_stop()
            pass
    lifetime.exit_with(getattr(args, "exit_with", None))
    if hasattr(signal, "SIGUSR1"):
        try:
            previous[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, bridge.progress)
        except ValueError:
            pass
    try:
        return bridge.run()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="trisitl plant", description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except AirframeError as exc:
        print(f"plant: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
