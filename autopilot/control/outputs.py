"""The actuator outputs as PX4's output module configures them (pure): output functions, PWM limits,
and the "Peripheral via Actuator Set" values that MAV_CMD_DO_SET_ACTUATOR drives.

PX4 (src/lib/mixer_module/): every output channel ``n`` of a driver has a function ``PWM_MAIN_FUNCn``
(output_functions.yaml: 0 Disabled, 1 Constant Min, 2 Constant Max, 101.. Motor 1..12, 201.. Servo
1..15, 301..306 Peripheral via Actuator Set 1..6) and PWM limits ``PWM_MAIN_DISn`` (disarmed),
``MINn``, ``MAXn``, ``FAILn`` (failsafe; -1: the function's own). The mixer maps each function's value
(-1..1; a motor's 0..1 thrust as -1..1) linearly onto MIN..MAX, clamped; a NaN value, an output not
armed, or a disabled channel gives the disarmed value; a flight termination (force_failsafe) gives
the failsafe value. A change of a function while armed is applied at the next disarm
(MixingOutput::updateSubscriptions returns while armed). SITL's pwm_out_sim reports these PWM values
(us) in actuator_outputs, which ACTUATOR_OUTPUT_STATUS and SERVO_OUTPUT_RAW carry.

Here the vehicle's first four outputs are wired to the plant: rotors 1-3 and the tail servo
(trisitl_foundation/hil.py's channels 0-3). Their functions are fixed to Motor 1-3 and Servo 1 (a
parameter set that would move a rotor elsewhere is refused whatever the arming state): what the plant
gets is always the controller's, never a peripheral's. Outputs 5-8 are spare, for peripherals.

:class:`ActuatorSet` holds the six values of Actuator Set 1..6 (PX4's FunctionActuatorSet: param7's
index 0 sets all six from param1..6, a NaN one included, which puts that output at its disarmed value;
another index is not handled). :class:`OutputMap` turns the outputs of one step into the PWM of every
channel.
"""

from __future__ import annotations

import math

OUTPUT_COUNT = 8  # PWM_MAIN 1..8 (PX4's SITL pwm_out_sim has 16; SERVO_OUTPUT_RAW's port 0 carries 8)
DISABLED, CONSTANT_MIN, CONSTANT_MAX = 0, 1, 2
MOTOR1, MOTOR_COUNT = 101, 12
SERVO1, SERVO_COUNT = 201, 15
ACTUATOR_SET1, ACTUATOR_SET_COUNT = 301, 6
FUNCTIONS = (
    DISABLED,
    CONSTANT_MIN,
    CONSTANT_MAX,
    *range(MOTOR1, MOTOR1 + MOTOR_COUNT),
    *range(SERVO1, SERVO1 + SERVO_COUNT),
    *range(ACTUATOR_SET1, ACTUATOR_SET1 + ACTUATOR_SET_COUNT),
)
WIRED = (MOTOR1, MOTOR1 + 1, MOTOR1 + 2, SERVO1)  # outputs 1-4: the plant's rotors 1-3 and the tail servo
FAILSAFE_OF_FUNCTION = -1  # PWM_MAIN_FAILn: the function's own failsafe value (the disarmed value here)

# pwm_out_sim's module_sim.yaml, standard_params: (minimum, maximum, default) of each PWM limit
DISARMED_LIMITS = (800, 2200, 900)
MIN_LIMITS = (800, 1400, 1000)
MAX_LIMITS = (1600, 2200, 2000)
FAIL_LIMITS = (FAILSAFE_OF_FUNCTION, 1500, FAILSAFE_OF_FUNCTION)


def param_name(kind: str, n: int) -> str:
    """``PWM_MAIN_<kind><n>``: kind FUNC, DIS, MIN, MAX or FAIL, output n from 1."""
    return f"PWM_MAIN_{kind}{n}"


class ActuatorSet:
    """The values of Peripheral via Actuator Set 1..6 (-1..1; NaN: the disarmed value)."""

    def __init__(self):
        self.values = [math.nan] * ACTUATOR_SET_COUNT

    def command(self, p) -> bool:
        """MAV_CMD_DO_SET_ACTUATOR's params (param1..7): True when it set the values (param7 rounds to 0)."""
        index = p[6]
        if not math.isfinite(index) or int(index + 0.5) != 0:
            return False
        self.values = [float(v) for v in p[:ACTUATOR_SET_COUNT]]
        return True


# the parameter names of each output, made once (pwm() reads three per output at every call)
_FUNC_NAMES = tuple(param_name("FUNC", n) for n in range(1, OUTPUT_COUNT + 1))
_LIMIT_NAMES = tuple(tuple(param_name(k, n) for k in ("DIS", "MIN", "MAX", "FAIL")) for n in range(1, OUTPUT_COUNT + 1))
_LIMITS = frozenset(name for names in _LIMIT_NAMES for name in names)  # a change to one: the limits read again


def _interpolate(value: float, lo: float, hi: float) -> int:
    """-1..1 onto lo..hi, clamped (PX4's math::interpolate, rounded)."""
    value = -1.0 if value < -1.0 else (1.0 if value > 1.0 else value)  # min(max(value, -1), 1), no calls
    return int(round(lo + (value + 1.0) * 0.5 * (hi - lo)))


_NONE, _MOTOR, _SERVO, _SET, _CONSTANT = range(5)  # where an output's value comes from


def _source(function: int) -> tuple[int, float]:
    """(kind, index or constant) of a function's value: a motor's thrust 0..1 (controls[index], as -1..1),
    the servo (controls[3]), an actuator set's value, a constant; _NONE: no value (disabled, or a motor
    or servo this vehicle does not have)."""
    if MOTOR1 <= function < MOTOR1 + 3:
        return _MOTOR, function - MOTOR1
    if function == SERVO1:
        return _SERVO, 3
    if ACTUATOR_SET1 <= function < ACTUATOR_SET1 + ACTUATOR_SET_COUNT:
        return _SET, function - ACTUATOR_SET1
    if function == CONSTANT_MIN:
        return _CONSTANT, -1.0
    if function == CONSTANT_MAX:
        return _CONSTANT, 1.0
    return _NONE, 0


class OutputMap:
    """The PWM (us) of each output from the step's motor and servo commands and the actuator set."""

    def __init__(self, params):
        self.params = params
        self.functions: tuple[int, ...] = ()
        self._sources: tuple[tuple[int, float], ...] = ()  # _source() of each function
        self._limits: tuple[tuple[int, ...], ...] | None = None  # (DIS, MIN, MAX, FAIL) of each output
        params.subscribe(self._changed)  # the limits read again after a change of one
        self.latch()

    def _changed(self, name: str, value: float) -> None:
        if name in _LIMITS:
            self._limits = None

    def latch(self) -> None:
        """Take the functions from the parameters (disarmed, and at arming: they hold while armed)."""
        get_int = self.params.get_int
        functions = tuple(get_int(name) for name in _FUNC_NAMES)
        if functions != self.functions:
            self.functions, self._sources = functions, tuple(_source(f) for f in functions)

    def pwm(self, controls, armed: bool, terminated: bool, actuator_set: ActuatorSet) -> list[int]:
        """Each output's PWM. ``controls``: rotors 1-3 as 0..1 of the maximum speed, the servo -1..1 (the
        plant's channel map). Disarmed, the functions are taken again from the parameters."""
        if not armed:
            self.latch()
        limits = self._limits
        if limits is None:
            get_int = self.params.get_int
            limits = self._limits = tuple(tuple(get_int(name) for name in names) for names in _LIMIT_NAMES)
        if terminated:
            return [disarmed if fail == FAILSAFE_OF_FUNCTION else fail for disarmed, _, _, fail in limits]
        if not armed:
            return [disarmed for disarmed, _, _, _ in limits]
        out = []
        values = actuator_set.values
        for (kind, k), (disarmed, lo, hi, _) in zip(self._sources, limits):
            if kind == _MOTOR:
                value = 2.0 * controls[k] - 1.0  # thrust 0..1 as -1..1
            elif kind == _SERVO:
                value = controls[k]
            elif kind == _SET:
                value = values[k]
            elif kind == _CONSTANT:
                value = k
            else:
                out.append(disarmed)
                continue
            out.append(_interpolate(value, lo, hi) if math.isfinite(value) else disarmed)
        return out
