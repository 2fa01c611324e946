"""The plant's state and parameter vectors: the slot of each quantity (pure).

A plant is two flat vectors of floats (:func:`trisitl_foundation.compiled.vector`): its state ``S``,
which a step changes, and its parameters ``P``, which the airframe and the options fix (and the
battery's ``SPEED_SCALE`` and a wind field's ``WIND``, written before each step). The compiled
kernels of :mod:`sitl_plant.actuators` and :mod:`sitl_plant.dynamics` read and write these slots; a
batch of plants (:mod:`sitl_plant.batch`) is the same vectors stacked, one row a vehicle.
"""

from __future__ import annotations

# ---------------------------------------------------------------- state S
POS = 0  # 3: position, m, NED
VEL = 3  # 3: velocity, m/s, NED
QUAT = 6  # 4: attitude quaternion (w, x, y, z), body FRD -> NED
OMEGA = 10  # 3: angular velocity, rad/s, body
ROTOR = 13  # 3: rotor speeds w1..w3, rpm
ALPHA = 16  # tail-servo angle, rad
TIME = 17  # s
ON_GROUND = 18  # 1.0 resting on the ground
ACCEL = 19  # 3: acceleration, m/s^2, NED (valid when ACCEL_VALID)
ACCEL_VALID = 22  # 0.0 after an integrated step: the acceleration is evaluated when outputs() asks
FORCE = 23  # 3: the rotors' body force F_ab of this step, N
TORQUE = 26  # 3: the body torque of this step (rotors, centre of gravity, disturbance), N m
STATE_SIZE = 29

# ---------------------------------------------------------------- parameters P
MASS = 0
GRAVITY = 1
J = 2  # 9: inertia, row-major, kg m^2
J_INV = 11  # 9: its inverse
DRAG = 20  # quadratic drag coefficient, N/(m/s)^2
C_T = 21  # thrust coefficient, N/rpm^2
K = 22  # c_Q / c_T, m
L1 = 23
L2 = 24
L3 = 25
LAG = 26  # 1 - exp(-dt / tau_motor): the motors' zero-order-hold lag per step (1: ideal)
SPEED_MAX = 27  # rotor_speed_max, rpm
SPEED_SCALE = 28  # top speed over rotor_speed_max (the battery's voltage sets it)
SERVO_MAX = 29  # servo_angle_max, rad
SLEW = 30  # servo_rate_max * dt, rad per step (inf: ideal)
DT = 31  # the plant step, s
GROUND = 32  # 1.0: the ground plane is there
GROUND_Z = 33  # m, NED
DIST_FORCE = 34  # 3: disturbance force, N, NED
DIST_TORQUE = 37  # 3: disturbance torque, N m, body
CG = 40  # 3: centre-of-gravity offset, m, body
WIND = 43  # 3: this step's wind, m/s, NED
PARAM_SIZE = 46
