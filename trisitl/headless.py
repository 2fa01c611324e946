"""Headless in-process flight: the pure controller wired straight to the pure
plant, no sockets and no wall clock. The paper reproduction, tests and
(later) tuning campaigns all fly through :func:`fly`.

The controller runs every ``1 / control_rate`` s of simulated time on the
plant's ground-truth state and its command is held (zero-order hold) over
the plant steps in between, as a discrete controller on a real vehicle.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from trisitl_foundation.airframe import Airframe
from trisitl_foundation.hil import BATTERY_RATE
from trisitl_foundation.rotations import (
    attitude_record,
    mat_t_mul,
    orthonormality_error,
    quat_to_rot,
    rotation_angle,
)

from autopilot.control.controller import GeometricController, VehicleState
from sitl_plant.actuators import ActuatorCommand
from sitl_plant.battery import BatteryConfig
from sitl_plant.dynamics import Plant, PlantConfig, RigidBodyState


@dataclass
class FlightLog:
    """One row per control step (arrays of shape (N,) or (N, 3))."""

    t: np.ndarray
    position: np.ndarray  # NED, m (plant truth at the control instant)
    velocity: np.ndarray
    euler: np.ndarray  # roll, pitch, yaw, rad
    angular_velocity: np.ndarray
    ref_position: np.ndarray
    ref_velocity: np.ndarray
    ref_acceleration: np.ndarray
    e_R_norm: np.ndarray  # ||e_R||, eq (11)
    attitude_error_angle: np.ndarray  # geodesic angle between R and R_d, rad
    thrust: np.ndarray  # commanded, N
    torque: np.ndarray  # commanded, N m
    chi: np.ndarray
    tail_angle: np.ndarray  # plant servo angle, rad
    rotor_speeds: np.ndarray  # plant rotor speeds, rpm
    cmd_tail_angle: np.ndarray
    cmd_rotor_speeds: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    saturated: np.ndarray  # (N, 4) bool
    orthonormality_error_max: float
    status: str  # "complete" or why the flight stopped early

    @property
    def position_error(self) -> np.ndarray:
        return self.position - self.ref_position

    @classmethod
    def from_rows(cls, rows, status: str = "complete", orthonormality_error_max: float = 0.0) -> "FlightLog":
        """A log of ``rows``, each a control step's values in :data:`COLUMNS`' order."""
        arrays = {
            name: np.array(col, dtype=int if name == "iterations" else bool if name == "saturated" else float)
            for name, col in zip(COLUMNS, zip(*rows))
        }
        return cls(orthonormality_error_max=orthonormality_error_max, status=status, **arrays)


# a FlightLog's per-step columns, in their order (the fields before orthonormality_error_max and status)
COLUMNS = tuple(f.name for f in dataclasses.fields(FlightLog))[:-2]


def feed_aiding(est, t: float, r) -> None:
    """The magnetometer, barometer and any GPS fix of one sensor reading into an estimator, in
    HIL_SENSOR / HIL_GPS units as they cross the wire."""
    est.update_mag(t, r.mag)
    est.update_baro(t, r.baro[0], r.baro[2])
    g = r.gps
    if g is not None:
        est.update_gps(
            t,
            g.lat * 1e-7,
            g.lon * 1e-7,
            g.alt * 1e-3,
            (g.vn * 0.01, g.ve * 0.01, g.vd * 0.01),
            g.fix_type,
            g.eph * 0.01,
            g.epv * 0.01,
        )


class OnSensors:
    """Fly :func:`fly` on the EKF fed by the plant's sensor models instead of on the truth.

    The flight starts in the air, but a real vehicle's EKF has been running
    on the ground before it took off (that is where it learns the gyro's
    turn-on bias): for ``settle_s`` s before t = 0 the EKF gets the sensors
    of the vehicle held still at its initial state, starting aligned at that
    state. Its estimate is put back into the plant's local frame through
    geodetic coordinates, GPS error included, as a real vehicle's would be.
    ``errors`` collects (t, attitude error rad, position error m) at each
    control step."""

    def __init__(self, noise="default", seed: int = 0, home=None, settle_s: float = 30.0):
        from trisitl_foundation.hil import DEFAULT_HOME

        self.noise, self.seed = noise, seed
        self.home = home or DEFAULT_HOME
        self.settle_s = settle_s
        self.errors: list[tuple[float, float, float]] = []

    def start(self, plant: Plant) -> None:
        from autopilot.estimation.ekf import Ekf
        from sitl_plant.sensors import SensorModel
        from trisitl_foundation.geodesy import LocalFrame

        self.frame = LocalFrame(self.home)
        self.sensors = SensorModel(self.home, seed=self.seed, noise=self.noise, rate=1.0 / plant.cfg.dt)
        self.ekf = Ekf()
        s = plant.state
        n = int(round(self.settle_s / plant.cfg.dt))
        self.ekf.initialize(-n * plant.cfg.dt, s.quaternion, s.velocity, *self.frame.to_geodetic(*s.position))
        self.k = 0
        if n:
            still = plant.outputs()  # no step taken yet: zero acceleration, the specific force of a vehicle at rest
            still = type(still)(
                still.time,
                type(s)(s.position, (0.0, 0.0, 0.0), s.quaternion, (0.0, 0.0, 0.0)),
                still.R,
                (0.0, 0.0, 0.0),
                still.specific_force,
                still.on_ground,
                still.rotor_speeds,
                still.servo_angle,
            )
            for j in range(n):
                self._feed(still, (j - n) * plant.cfg.dt)

    def feed(self, plant: Plant, t: float) -> None:
        self._feed(plant.outputs(), t)

    def _feed(self, outputs, t: float) -> None:
        r = self.sensors.read(outputs, self.k)
        self.k += 1
        self.ekf.update_imu(t, r.accel, r.gyro)
        feed_aiding(self.ekf, t, r)

    def vehicle_state(self, t: float, truth: VehicleState) -> VehicleState:
        e = self.ekf.estimate(t)
        if e is None:
            return truth
        pos = self.frame.to_ned(e.lat, e.lon, e.alt)
        self.errors.append((t, rotation_angle(mat_t_mul(e.R, truth.R)), math.dist(pos, truth.position)))
        return VehicleState(pos, e.velocity, e.R, e.angular_velocity)


def fly(
    airframe: Airframe,
    controller: GeometricController,
    reference,
    duration: float,
    control_rate: float = 60.0,
    plant_config: PlantConfig | None = None,
    initial_state: RigidBodyState | None = None,
    plant_dt: float | None = None,
    initial_actuators: ActuatorCommand | None = None,
    on_sensors: OnSensors | None = None,
) -> FlightLog:
    """Fly ``reference`` for ``duration`` s; ``reference.sample(t)`` gives setpoints.

    ``initial_actuators`` sets the rotor speeds and tail angle at t = 0
    (default: stopped); ``on_sensors`` flies on the EKF instead of the truth."""
    cfg = plant_config or PlantConfig(ground=False)
    if plant_dt is not None:
        cfg.dt = plant_dt
    Tc = 1.0 / control_rate
    sub = max(1, round(Tc / cfg.dt))
    if abs(sub * cfg.dt - Tc) > 1e-9 * Tc:
        raise ValueError(f"control period {Tc} s is not a whole number of plant steps {cfg.dt} s")
    plant = Plant(airframe, cfg, initial_state)
    if initial_actuators is not None:
        plant.actuators.reset(initial_actuators.rotor_speeds, initial_actuators.servo_angle)
    if on_sensors is not None:
        on_sensors.start(plant)
    n = int(round(duration * control_rate)) + 1
    cols = {
        k: np.zeros((n, 3))
        for k in (
            "position",
            "velocity",
            "euler",
            "angular_velocity",
            "ref_position",
            "ref_velocity",
            "ref_acceleration",
            "torque",
            "chi",
            "rotor_speeds",
            "cmd_rotor_speeds",
        )
    }
    scal = {
        k: np.zeros(n)
        for k in ("t", "e_R_norm", "attitude_error_angle", "thrust", "tail_angle", "cmd_tail_angle", "residual")
    }
    iterations = np.zeros(n, dtype=int)
    saturated = np.zeros((n, 4), dtype=bool)
    ortho_max = 0.0
    status = "complete"
    rows = n
    for i in range(n):
        t = i * Tc
        s = plant.state
        R = quat_to_rot(s.quaternion)
        est = VehicleState(s.position, s.velocity, R, s.angular_velocity)
        if on_sensors is not None:
            est = on_sensors.vehicle_state(t, est)
        ref = reference.sample(t)
        out = controller.update(est, ref, Tc)
        alloc = out.allocation
        cmd = ActuatorCommand(alloc.rotor_speeds, alloc.servo_angle)
        scal["t"][i] = t
        cols["position"][i] = s.position
        cols["velocity"][i] = s.velocity
        cols["euler"][i], scal["e_R_norm"][i], scal["attitude_error_angle"][i] = attitude_record(R, out.R_d, out.e_R)
        cols["angular_velocity"][i] = s.angular_velocity
        cols["ref_position"][i] = ref.position
        cols["ref_velocity"][i] = ref.velocity
        cols["ref_acceleration"][i] = ref.acceleration
        cols["torque"][i] = out.torque
        cols["chi"][i] = out.chi
        cols["rotor_speeds"][i] = plant.actuators.rotor_speeds
        cols["cmd_rotor_speeds"][i] = alloc.rotor_speeds
        scal["thrust"][i] = out.thrust
        scal["tail_angle"][i] = plant.actuators.alpha
        scal["cmd_tail_angle"][i] = alloc.servo_angle
        scal["residual"][i] = alloc.residual
        iterations[i] = alloc.iterations
        saturated[i] = alloc.saturated
        if not all(math.isfinite(c) for c in s.position):
            status, rows = f"non-finite state at t={t:.3f} s", i + 1
            break
        if i == n - 1:
            break
        for j in range(sub):
            if on_sensors is not None:
                on_sensors.feed(plant, t + j * cfg.dt)
            plant.step(cmd)
        ortho_max = max(ortho_max, orthonormality_error(plant.R))
    trim = {k: v[:rows] for k, v in {**cols, **scal}.items()}
    return FlightLog(
        iterations=iterations[:rows],
        saturated=saturated[:rows],
        orthonormality_error_max=ortho_max,
        status=status,
        **trim,
    )


class SimulatedVehicle:
    """The whole flight stack (commander, navigator, controller, estimator, failure
    injection) on the pure plant, in one process: no sockets, no wall clock, fully
    deterministic. It steps :class:`autopilot.flight_stack.FlightStack` exactly as the
    MAVLink node does: the sample, the answer, the aiding sensors.

    Ground truth reaches the estimator through geodetic coordinates, as over
    the wire (without the wire's integer quantisation); with
    ``estimator="ekf"`` the EKF gets the plant's sensor models instead
    (``sensor_noise`` off, default or a NoiseConfig; ``seed``). ``truth`` is the
    airframe the plant flies when it differs from the one the autopilot believes
    (``airframe``). For unit tests of modes and failsafes, and for headless
    campaigns of many flights.
    """

    def __init__(
        self,
        airframe: Airframe,
        params=None,
        home=None,
        plant_config: PlantConfig | None = None,
        param_overrides: dict | None = None,
        mission_store=None,
        estimator: str = "groundtruth",
        sensor_noise="off",
        seed: int = 0,
        truth: Airframe | None = None,
    ):
        from autopilot.estimation.ekf import ekf_from_params
        from autopilot.estimation.estimator import GroundTruthEstimator
        from autopilot.flight_stack import FlightStack
        from autopilot.system.params import ParamStore
        from sitl_plant.sensors import SensorModel
        from trisitl_foundation.geodesy import LocalFrame
        from trisitl_foundation.hil import DEFAULT_HOME

        self.af = airframe
        self.params = params or ParamStore(airframe.mass, None, param_overrides)
        if estimator not in ("groundtruth", "ekf"):
            raise ValueError(f"estimator must be groundtruth or ekf, got {estimator!r}")
        self.use_ekf = estimator == "ekf"
        self.estimator = ekf_from_params(self.params) if self.use_ekf else GroundTruthEstimator()
        self.stack = FlightStack(airframe, self.params, self.estimator, mission_store)
        self.commander = self.stack.commander
        self.frame = LocalFrame(home or DEFAULT_HOME)
        plant_af = truth or airframe
        self.plant = Plant(
            plant_af,
            plant_config
            or PlantConfig(dt=0.004, battery=BatteryConfig(plant_af.battery) if plant_af.battery is not None else None),
        )
        self.battery_every = max(1, round(1.0 / (BATTERY_RATE * self.plant.cfg.dt)))  # the plant process's rate
        self.sensors = SensorModel(home or DEFAULT_HOME, seed=seed, noise=sensor_noise, rate=1.0 / self.plant.cfg.dt)
        self.step_index = 0
        self.epoch = 1.0  # s, like the plant process's time_usec
        self.events: list[tuple[float, object]] = []  # (time, event) as the stack queued them

    @property
    def time(self) -> float:
        return self.epoch + self.plant.time

    def run(self, seconds: float, each_step=None) -> None:
        """Advance ``seconds`` of simulated time; ``each_step(self)`` runs before every step."""
        from autopilot.flight_stack import GpsSample, SensorSample
        from sitl_plant.bridge import battery_message
        from trisitl_foundation.hil import SENSOR_FIELDS

        p, stack, est, frame = self.plant, self.stack, self.estimator, self.frame
        use_ekf, read = self.use_ekf, self.sensors.read
        sensor_sample, after_answer, plant_step = stack.sensor_sample, stack.after_answer, p.step
        for _ in range(int(round(seconds / p.cfg.dt))):
            if each_step is not None:
                each_step(self)
            t = self.epoch + p.time  # self.time
            t_us = int(round(t * 1e6))
            gps = None
            if use_ekf:  # the plant's sensor models, through the flight stack as the node feeds it
                r = read(p.outputs(), self.step_index)
                baro = r.baro
                sample = SensorSample(t_us, SENSOR_FIELDS, r.accel, r.gyro, r.mag, baro[0], baro[2], baro[1])
                if r.gps is not None:
                    gps = GpsSample(t_us, r.gps)
            else:  # the plant's state fields as they are (no RigidBodyState built per step)
                pos, vel, quat, omega = p.kinematics()
                lat, lon, alt = frame.to_geodetic(pos[0], pos[1], pos[2])
                est.update_ground_truth(t, quat, omega, lat, lon, alt, vel)
                sample = SensorSample(t_us, 0, _ZERO, _ZERO, _ZERO, 0.0, 0.0, 0.0)
            if p.battery is not None and self.step_index % self.battery_every == 0:  # as the plant process
                stack.battery_status(battery_message(p.battery))
            self.step_index += 1
            out = sensor_sample(sample)
            after_answer(gps)
            # the outputs have the command's two fields (rotor_speeds, servo_angle): no copy into one
            plant_step(out if out.armed else _STOP)  # type: ignore[arg-type]  # (the two fields, as said above)
            if stack.events:
                self.events.extend((t, ev) for ev in stack.events.drain())

    def statustexts(self) -> list[tuple[float, int, str]]:
        """What the vehicle said (STATUSTEXT), in order: (time, severity, text)."""
        from autopilot.system.events import StatusText

        return [(t, ev.severity, ev.text) for t, ev in self.events if isinstance(ev, StatusText)]

    def texts(self) -> list[str]:
        return [text for _, _, text in self.statustexts()]


_ZERO = (0.0, 0.0, 0.0)
_STOP = ActuatorCommand.stopped()
