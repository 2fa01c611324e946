"""N vehicles flown in one call: plants and controllers stepped together by compiled code.

:func:`fly_batch` flies each :class:`BatchVehicle` (its own airframe, plant options, gains,
resolver, envelope, reference and initial state) on ground truth as :func:`trisitl.headless.fly`
flies one, with the whole loop (controller at its rate, the plant's steps between) inside one
compiled kernel, :func:`fly_kernel`. It calls the same kernels as the single-vehicle classes
(:func:`autopilot.control.controller.control_step`, :func:`sitl_plant.dynamics.plant_step`), so a
vehicle of a batch flies the same flight, to the bit, as it does alone (tests/test_batch.py).
Plants with turbulence, gusts or a battery (whose models are Python) are refused here: step them
with :class:`sitl_plant.batch.PlantBatch`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from trisitl_foundation.airframe import Airframe
from trisitl_foundation.compiled import COMPILED, kernel, mark_warm, pmax
from trisitl_foundation.rotations import (
    attitude_record,
    orthonormality_error,
    quat_to_rot,
)

from autopilot.control.batch import ControllerBatch
from autopilot.control.controller import GeometricController, control_step
from autopilot.control.layout import (
    CHI_OUT,
    E_R,
    ITERATIONS,
    R_D,
    RESIDUAL,
    ROTOR_SPEEDS,
    SATURATED,
    SERVO_ANGLE,
    THRUST,
    TORQUE,
)
from sitl_plant.actuators import ActuatorCommand
from sitl_plant.batch import PlantBatch
from sitl_plant.dynamics import Plant, PlantConfig, RigidBodyState, plant_step
from sitl_plant.layout import ALPHA, OMEGA, POS, QUAT, ROTOR, VEL
from trisitl.headless import FlightLog

# the log of one control step of one vehicle: the fields and their first column
LOG_FIELDS = {
    "position": (0, 3),
    "velocity": (3, 3),
    "quaternion": (6, 4),
    "angular_velocity": (10, 3),
    "rotor_speeds": (13, 3),  # the plant's, at the control step
    "tail_angle": (16, 1),
    "thrust": (17, 1),  # the command of the step: eq (16)
    "torque": (18, 3),
    "chi": (21, 3),
    "cmd_rotor_speeds": (24, 3),
    "cmd_tail_angle": (27, 1),
    "residual": (28, 1),
    "iterations": (29, 1),
    "R_d": (30, 9),  # the desired attitude, row-major
    "e_R": (39, 3),
    "saturated": (42, 4),  # 1.0: rotors 1-3, the servo at a limit
}
LOG_SIZE = 46
REFERENCE_SIZE = 10  # position 3, velocity 3, acceleration 3, yaw


@kernel
def fly_kernel(PS, PP, CS, CP, CO, refs, Tc, sub, log, rows):
    """Fly every vehicle ``k`` (plant row ``PS[k]``, ``PP[k]``; controller row ``CS[k]``, ``CP[k]``,
    ``CO[k]``) through its references ``refs[k, i]`` (one a control step ``Tc``), ``sub`` plant steps a
    control step; the log of each control step into ``log[k, i]``, the rows flown into ``rows[k]``
    (fewer than all when the state went non-finite)."""
    n = len(refs[0])
    for k in range(len(PS)):
        S, P, cs, cp, co = PS[k], PP[k], CS[k], CP[k], CO[k]
        rows[k] = n
        for i in range(n):
            x = (S[POS], S[POS + 1], S[POS + 2])
            v = (S[VEL], S[VEL + 1], S[VEL + 2])
            q = (S[QUAT], S[QUAT + 1], S[QUAT + 2], S[QUAT + 3])
            w = (S[OMEGA], S[OMEGA + 1], S[OMEGA + 2])
            R = quat_to_rot(q)
            r = refs[k][i]
            control_step(
                cs,
                cp,
                co,
                x,
                v,
                R,
                w,
                (r[0], r[1], r[2]),
                (r[3], r[4], r[5]),
                (r[6], r[7], r[8]),
                r[9],
                Tc,
                False,
            )
            c1, c2, c3, ca = co[ROTOR_SPEEDS], co[ROTOR_SPEEDS + 1], co[ROTOR_SPEEDS + 2], co[SERVO_ANGLE]
            L = log[k][i]
            for j in range(13):  # position, velocity, quaternion, angular velocity
                L[j] = S[POS + j]
            L[13], L[14], L[15], L[16] = S[ROTOR], S[ROTOR + 1], S[ROTOR + 2], S[ALPHA]
            L[17] = co[THRUST]
            L[18], L[19], L[20] = co[TORQUE], co[TORQUE + 1], co[TORQUE + 2]
            L[21], L[22], L[23] = co[CHI_OUT], co[CHI_OUT + 1], co[CHI_OUT + 2]
            L[24], L[25], L[26], L[27] = c1, c2, c3, ca
            L[28] = co[RESIDUAL]
            L[29] = co[ITERATIONS]
            for j in range(9):
                L[30 + j] = co[R_D + j]
            for j in range(3):
                L[39 + j] = co[E_R + j]
            for j in range(4):
                L[42 + j] = co[SATURATED + j]
            if not (math.isfinite(x[0]) and math.isfinite(x[1]) and math.isfinite(x[2])):
                rows[k] = i + 1
                break
            if i == n - 1:
                break
            for _ in range(sub):
                plant_step(S, P, c1, c2, c3, ca)


@kernel
def flight_columns(L, rows, euler, e_R_norm, angle, ortho):
    """The columns :func:`trisitl.headless.fly` works out from a control step's state and outputs, for
    rows ``L[:rows]`` of a vehicle's log: the Euler angles of its attitude, ``|e_R|``, the angle from
    ``R_d`` to ``R``, and (``ortho[0]``) the largest orthonormality error after a control period."""
    for i in range(rows):
        r = L[i]
        R = quat_to_rot((r[6], r[7], r[8], r[9]))
        R_d = ((r[30], r[31], r[32]), (r[33], r[34], r[35]), (r[36], r[37], r[38]))
        e, e_R_norm[i], angle[i] = attitude_record(R, R_d, (r[39], r[40], r[41]))
        euler[i][0], euler[i][1], euler[i][2] = e[0], e[1], e[2]
        if i > 0:  # fly() takes it after each control period's plant steps: the next row's state
            ortho[0] = pmax(ortho[0], orthonormality_error(R))


@dataclass
class BatchVehicle:
    """One vehicle of a batch: what :func:`trisitl.headless.fly` takes for one."""

    airframe: Airframe  # what the plant flies
    controller: GeometricController
    reference: object  # .sample(t) -> ReferenceSample
    plant_config: PlantConfig | None = None  # default PlantConfig(ground=False)
    initial_state: RigidBodyState | None = None
    initial_actuators: ActuatorCommand | None = None


@dataclass
class BatchLog:
    """The flights of a batch: ``log[k, i]`` the control step ``i`` of vehicle ``k`` (LOG_FIELDS),
    ``rows[k]`` the steps it flew; the plants and controllers, views of the batch, at the end."""

    t: np.ndarray
    log: np.ndarray
    rows: list[int]
    plants: list[Plant]
    controllers: list[GeometricController]
    refs: np.ndarray  # refs[k, i]: vehicle k's reference at control step i (REFERENCE_SIZE)

    def field(self, k: int, name: str) -> np.ndarray:
        """Vehicle ``k``'s ``name`` over the steps it flew (rows, columns)."""
        c, w = LOG_FIELDS[name]
        return self.log[k, : self.rows[k], c : c + w]

    def flight_log(self, k: int) -> FlightLog:
        """Vehicle ``k``'s flight as :func:`trisitl.headless.fly` logs it: the same columns, worked out
        from the same floats by the same functions."""
        rows = self.rows[k]
        L = self.log[k, :rows]
        euler, e_R_norm, angle = np.zeros((rows, 3)), np.zeros(rows), np.zeros(rows)
        ortho = np.zeros(1)
        if COMPILED:
            flight_columns(L, rows, euler, e_R_norm, angle, ortho)
        else:  # nested lists: what interpreted kernels index fast
            cols = (euler.tolist(), e_R_norm.tolist(), angle.tolist(), [0.0])
            flight_columns(L.tolist(), rows, *cols)
            euler, e_R_norm, angle, ortho = (np.array(c) for c in cols)
        ortho_max = float(ortho[0])
        x = L[:, 0:3]
        status = "complete"
        if rows < len(self.t) or not np.all(np.isfinite(x[-1])):
            status = f"non-finite state at t={self.t[rows - 1]:.3f} s"
        ref = self.refs[k, :rows]
        return FlightLog(
            t=self.t[:rows].copy(),
            position=x.copy(),
            velocity=L[:, 3:6].copy(),
            euler=euler,
            angular_velocity=L[:, 10:13].copy(),
            ref_position=ref[:, 0:3].copy(),
            ref_velocity=ref[:, 3:6].copy(),
            ref_acceleration=ref[:, 6:9].copy(),
            e_R_norm=e_R_norm,
            attitude_error_angle=angle,
            thrust=L[:, 17].copy(),
            torque=L[:, 18:21].copy(),
            chi=L[:, 21:24].copy(),
            tail_angle=L[:, 16].copy(),
            rotor_speeds=L[:, 13:16].copy(),
            cmd_tail_angle=L[:, 27].copy(),
            cmd_rotor_speeds=L[:, 24:27].copy(),
            iterations=L[:, 29].astype(int),
            residual=L[:, 28].copy(),
            saturated=L[:, 42:46] != 0.0,
            orthonormality_error_max=ortho_max,
            status=status,
        )


def fly_batch(vehicles: Sequence[BatchVehicle], duration: float, control_rate: float = 60.0) -> BatchLog:
    """Fly every vehicle for ``duration`` s on ground truth, the controller at ``control_rate``,
    all in one compiled call."""
    Tc = 1.0 / control_rate
    plants = []
    sub = None
    for v in vehicles:
        cfg = v.plant_config or PlantConfig(ground=False)
        s = max(1, round(Tc / cfg.dt))
        if abs(s * cfg.dt - Tc) > 1e-9 * Tc:
            raise ValueError(f"control period {Tc} s is not a whole number of plant steps {cfg.dt} s")
        if sub is not None and s != sub:
            raise ValueError("the vehicles of a batch share the plant step")
        sub = s
        plant = Plant(v.airframe, cfg, v.initial_state)
        if plant._wind_field is not None or plant.battery is not None:
            raise ValueError("fly_batch flies constant wind only and no battery (use sitl_plant.batch.PlantBatch)")
        if v.initial_actuators is not None:
            plant.actuators.reset(v.initial_actuators.rotor_speeds, v.initial_actuators.servo_angle)
        plants.append(plant)
    n = int(round(duration * control_rate)) + 1
    N = len(plants)
    refs = np.zeros((N, n, REFERENCE_SIZE))
    for k, v in enumerate(vehicles):
        for i in range(n):
            r = v.reference.sample(i * Tc)  # type: ignore[attr-defined]  # any reference with sample(t)
            refs[k, i] = (*r.position, *r.velocity, *r.acceleration, r.yaw)
    pb = PlantBatch(plants)
    cb = ControllerBatch([v.controller for v in vehicles])
    log = np.zeros((N, n, LOG_SIZE))
    rows = np.zeros(N, dtype=np.int64)
    if COMPILED:
        fly_kernel(pb.S, pb.P, cb.S, cb.P, cb.O, refs, Tc, sub or 1, log, rows)
    else:  # nested lists: what interpreted kernels index fast
        log_rows, row_list = log.tolist(), [0] * N
        fly_kernel(pb.S, pb.P, cb.S, cb.P, cb.O, refs.tolist(), Tc, sub or 1, log_rows, row_list)
        log, rows = np.array(log_rows), np.array(row_list)
    return BatchLog(np.arange(n) * Tc, log, [int(r) for r in rows], plants, cb.controllers, refs)


def warm_up() -> float:
    """Call every kernel once (a plant step and its outputs, a control step, an attitude step, a
    resolver, the batches): compiled into the cache on a fresh installation, loaded from it after;
    the cache then marked complete (``trisitl run`` fills a cache that is not). The seconds it took.
    The test session calls it before its workers start (tests/conftest.py), so that they, and the
    SITL pairs they start, load the kernels rather than each compiling them."""
    import time

    from autopilot.control.allocation import ActuatorLimits, AllocationModel, NewtonResolver
    from autopilot.control.controller import AttitudeReference, ReferenceSample, VehicleState
    from autopilot.motion_planning.reference import HoldReference
    from trisitl_foundation.airframe import load_airframe

    t0 = time.perf_counter()
    af = load_airframe()
    plant = Plant(af, PlantConfig())
    plant.step(ActuatorCommand((3000.0, 3000.0, 3000.0), 0.0))
    plant.outputs()
    c = GeometricController(af)
    eye = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    s = VehicleState((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), eye, (0.0, 0.0, 0.0))
    c.update(s, ReferenceSample((0.0, 0.0, -1.0)), 0.004)
    c.update_attitude(s, AttitudeReference((0.0, 0.0, -1.0), thrust=0.5), 0.004)
    NewtonResolver(AllocationModel.from_airframe(af), ActuatorLimits.from_airframe(af), af.weight).resolve(
        (0.0, 0.0, 0.0), af.weight
    )
    fly_batch([BatchVehicle(af, GeometricController(af), HoldReference((0.0, 0.0, -1.0)))], 0.05, 50.0)
    PlantBatch([Plant(af, PlantConfig())]).step()
    mark_warm()
    return time.perf_counter() - t0
