"""The controller's state, parameter and output vectors: the slot of each quantity (pure).

A :class:`~autopilot.control.controller.GeometricController` is three flat vectors of floats
(:func:`trisitl_foundation.compiled.vector`): its state ``S`` (the integrator, the filters, the
resolver's warm start), which a step changes; its parameters ``P`` (gains, airframe, envelope,
resolver), which the configuration fixes; and the step's outputs ``O`` (the command and the
errors). Its parts (the position controller, the desired rates, the resolver) are views of their
slots. The compiled kernels of :mod:`autopilot.control.controller`, :mod:`~autopilot.control.allocation`,
:mod:`~autopilot.control.position_control` and :mod:`~autopilot.control.envelope` read and write
these slots; a batch of controllers (:mod:`autopilot.control.batch`) is the same vectors stacked,
one row a vehicle. Flags are 1.0 (true) or 0.0.
"""

from __future__ import annotations

# ---------------------------------------------------------------- state S
CHI = 0  # 3: the integrator chi = int e_x dt, m s
E_X_LAST = 3  # 3: e_x of the last update (what accumulate adds)
A_PREV = 6  # 3: the last limited thrust vector A (the envelope's fall-back), N
R_D_PREV = 9  # 9: the last R_d (desired_attitude's fall-back), row-major
HAS_R_D_PREV = 18
RATES_PREV = 19  # 9: the R_d the desired rates differentiate from
HAS_RATES_PREV = 28
OMEGA_D = 29  # 3: the filtered desired rate, rad/s
OMEGA_D_DOT = 32  # 3: its filtered derivative, rad/s^2
LAST = 35  # 4: the Newton resolver's last unlimited solution (f1, f2, f3, alpha)
HAS_LAST = 39
STATE_SIZE = 40

# ---------------------------------------------------------------- parameters P
MASS = 0
GRAVITY = 1
K_X = 2
K_V = 3
K_I = 4
CHI_MAX = 5
K_R = 6
K_OMEGA = 7
J = 8  # 9: inertia the controller believes, row-major
RATES_TAU = 17  # the desired rates' filter time constant, s
RATES_ZERO = 18  # 1.0: mode "zero" (Omega_d = 0)
RATE_MAX = 19  # bound of the filtered Omega_d, rad/s (when HAS_RATE_MAX)
HAS_RATE_MAX = 20
ENVELOPE = 21  # 1.0: the envelope limits A
THRUST_MIN = 22  # N
THRUST_MAX = 23  # N
TAN_TILT = 24  # tan(tilt_max)
TAN_TILT_LAND = 25  # tan(tilt_max_land)
TILT_MAX = 26  # rad
TILT_MAX_LAND = 27  # rad
ENV_RATE_MAX = 28  # the envelope's rate_max, rad/s (the attitude setpoint's bound)
COLLECTIVE_MAX = 29  # N: AttitudeReference.thrust = 1
# the resolver: its model (AllocationModel), limits (ActuatorLimits) and options
L1 = 30
L2 = 31
L3 = 32
KQ = 33  # k = c_Q / c_T, m
C_T = 34
PITCH_REACTION = 35  # 1.0: the exact model (k f1 sin a in tau_y)
MAGNITUDE = 36  # 1.0: thrust condition "magnitude"; 0.0: "vertical"
SPEED_MIN = 37  # rpm
SPEED_MAX = 38  # rpm
SERVO_MAX = 39  # rad
F_MIN = 40  # c_T rotor_speed_min^2, N
F_MAX = 41  # c_T rotor_speed_max^2, N
TAN_SERVO_MAX = 42  # tan(servo_angle_max)
NEWTON = 43  # 1.0: the Newton resolver; 0.0: the closed form
MAX_ITERATIONS = 44
TOLERANCE = 45
WEIGHT = 46  # N: the weight the Newton trim is for
TRIM = 47  # 4: the hover trim (f1, f2, f3, alpha)
WARM_START = 51
DESATURATE = 52
PARAM_SIZE = 53

# ---------------------------------------------------------------- outputs O
THRUST = 0  # N, eq (16)
TORQUE = 1  # 3: N m, eq (10)
R_D = 4  # 9: desired attitude, row-major
OMEGA_D_OUT = 13  # 3
E_X = 16  # 3
E_V = 19  # 3
E_R = 22  # 3
E_OMEGA = 25  # 3
CHI_OUT = 28  # 3
FROZEN = 31
LIMITED = 32
# the allocation (autopilot.control.allocation.Allocation)
THRUSTS = 33  # 3: N
SERVO_ANGLE = 36  # rad
ROTOR_SPEEDS = 37  # 3: rpm
ITERATIONS = 40
RESIDUAL = 41
SATURATED = 42  # 4: rotors 1-3, servo
THRUST_GIVEN_UP = 46
YAW_GIVEN_UP = 47
OUTPUT_SIZE = 48
