"""The parameters of control: the paper's controller and resolver, the thrust-vector envelope, the outputs.

Declared here, next to the code that reads them (``autopilot/flight_stack.py`` builds the controller
from CONTROLLER, ``envelope.py`` reads ENVELOPE, ``outputs.py`` OUTPUTS); ``autopilot/parameters.py``
puts the groups in the PARAM_VALUE order.
"""

from __future__ import annotations

from autopilot.control import outputs
from autopilot.control.controller import Gains
from autopilot.system.params import FLOAT, INT32, ParamDef

_g = Gains()  # Table 2: one source for the defaults

# --- the paper's controller (Table 2) and resolver
CONTROLLER: tuple[ParamDef, ...] = (
    ParamDef("TRI_KX", _g.k_x, 0.01, 100.0, FLOAT, "position gain k_x (per unit mass), eq 15", unit="1/s^2"),
    ParamDef("TRI_KV", _g.k_v, 0.01, 100.0, FLOAT, "velocity gain k_v (per unit mass), eq 15", unit="1/s"),
    ParamDef("TRI_KI", _g.k_i, 0.0, 100.0, FLOAT, "position integral gain k_i (per unit mass), eq 15", unit="1/s^3"),
    ParamDef("TRI_KR", _g.k_R, 0.01, 1000.0, FLOAT, "attitude gain k_R (per unit inertia), eq 10", unit="1/s^2"),
    ParamDef(
        "TRI_KOMEGA",
        _g.k_Omega,
        0.01,
        1000.0,
        FLOAT,
        "angular-rate gain k_Omega (per unit inertia), eq 10",
        unit="1/s",
    ),
    ParamDef("TRI_CHI_MAX", _g.chi_max, 0.0, 100.0, FLOAT, "integrator saturation ||chi|| (m s)", unit="m s"),
    # 0.02 s suits the 250 Hz controller of real flights (0.15 s lags it: 14 cm tracking error
    # on a 1 m move); the paper preset (60 Hz, impulsive corners) uses Gains' 0.15 s
    ParamDef("TRI_RATES_TAU", 0.02, 0.0, 2.0, FLOAT, "Omega_d filter time constant (s)", unit="s"),
    ParamDef("TRI_CTRL_RATE", 250.0, 10.0, 1000.0, FLOAT, "controller rate on the plant clock (Hz)", unit="Hz"),
    ParamDef("TRI_RESOLVER", 0, 0, 1, INT32, "command signal resolver: 0 closed form, 1 Newton-Raphson"),
    ParamDef("TRI_NR_ITER", 12, 1, 50, INT32, "Newton-Raphson iteration cap per input"),
    ParamDef("TRI_ALLOC_MODEL", 0, 0, 1, INT32, "resolver torque model: 0 exact, 1 the paper's eq 30"),
)

# --- thrust-vector envelope (envelope.py, docs/safety.md); PX4's meanings
ENVELOPE: tuple[ParamDef, ...] = (
    ParamDef(
        "MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, FLOAT, "maximum tilt of the thrust vector in flight (deg)", unit="deg"
    ),
    ParamDef(
        "MPC_TILTMAX_LND",
        12.0,
        10.0,
        89.0,
        FLOAT,
        "maximum tilt of the thrust vector near the ground (deg)",
        unit="deg",
    ),
    ParamDef(
        "MPC_THR_MIN",
        0.12,
        0.05,
        0.5,
        FLOAT,
        "minimum collective thrust, fraction of the maximum (upward, never negative)",
        unit="norm",
    ),
    ParamDef("MPC_THR_MAX", 1.0, 0.5, 1.0, FLOAT, "maximum collective thrust, fraction of the maximum", unit="norm"),
    ParamDef(
        "TRI_OMEGA_D_MAX",
        220.0,
        30.0,
        1000.0,
        FLOAT,
        "bound of the desired-rate feedforward Omega_d: its roll-pitch norm and its yaw (deg/s)",
        unit="deg/s",
    ),
)


def _outputs() -> tuple[ParamDef, ...]:
    """PWM_MAIN_FUNCn, DISn, MINn, MAXn, FAILn of outputs 1..8 (PX4's pwm_out_sim, outputs.py)."""
    o = outputs
    defs = []
    for n in range(1, o.OUTPUT_COUNT + 1):
        name = o.param_name
        if n <= len(o.WIRED):  # wired to the plant's rotors and servo: their function only
            w = o.WIRED[n - 1]
            what = f"Motor {w - o.MOTOR1 + 1}" if w < o.SERVO1 else "Servo 1 (the tail servo)"
            defs.append(
                ParamDef(
                    name("FUNC", n),
                    w,
                    w,
                    w,
                    INT32,
                    f"output {n} function: {w}, {what} (wired to the plant; no other function)",
                    values=(w,),
                )
            )
        else:
            defs.append(
                ParamDef(
                    name("FUNC", n),
                    o.DISABLED,
                    0,
                    o.ACTUATOR_SET1 + o.ACTUATOR_SET_COUNT - 1,
                    INT32,
                    f"output {n} function: 0 disabled, 1 constant min, 2 constant max, 101-112 "
                    "motor 1-12, 201-215 servo 1-15, 301-306 peripheral via actuator set 1-6 "
                    "(applied at the next disarm)",
                    values=o.FUNCTIONS,
                )
            )
        for kind, (lo, hi, default), what in (
            ("DIS", o.DISARMED_LIMITS, "disarmed value (us)"),
            ("MIN", o.MIN_LIMITS, "minimum value (us)"),
            ("MAX", o.MAX_LIMITS, "maximum value (us)"),
            ("FAIL", o.FAIL_LIMITS, "failsafe value (us; -1: the function's, the disarmed value)"),
        ):
            defs.append(ParamDef(name(kind, n), default, lo, hi, INT32, f"output {n} {what}", unit="us"))
    return tuple(defs)


# --- the outputs' functions and PWM limits (outputs.py)
OUTPUTS = _outputs()

PARAMS = (*CONTROLLER, *ENVELOPE, *OUTPUTS)
