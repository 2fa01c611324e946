import math

import pytest

from trisitl.foundation.airframe import load_airframe


@pytest.fixture(scope="session")
def airframe():
    return load_airframe()


@pytest.fixture(scope="session")
def hover_snapshot(airframe):
    """The default vehicle (SimulatedVehicle: ground truth, default parameters, the battery)
    armed, taken off and holding at MIS_TAKEOFF_ALT (flight_helpers.take_off), flown once
    for the session. Never fly it: take a copy.deepcopy (a ground-truth flight continues
    from a copy exactly as the original would)."""
    from flight_helpers import take_off
    from trisitl.headless import SimulatedVehicle

    return take_off(SimulatedVehicle(airframe))


# Numbers derived by hand in docs/flight-model.md (frames, exact torque model,
# hover trim), not taken from this code.
NOTES_K = 2.9250e-9 / 1.4865e-7  # c_Q / c_T = 0.019677 m
NOTES_TAIL_TRIM = math.atan(NOTES_K / 0.35)  # 0.05616 rad
NOTES_DELTA = 0.02806  # thrust tilt at hover, rad
NOTES_LATERAL_SS = 9.81 * math.sin(NOTES_DELTA) / 5.6  # 0.04915 m: k_x e_y = g sin(delta)

# A complete, valid airframe file (the paper's vehicle), for tests that edit one
GOOD_AIRFRAME_TOML = """
mass = 1.12
g = 9.81
c_T = 1.4865e-7
c_Q = 2.9250e-9
J = [[0.0095, 0, 0], [0, 0.0095, 0], [0, 0, 0.0186]]
l1 = 0.35
l2 = 0.35
l3 = 0.35
[actuators]
rotor_speed_min = 1000.0
rotor_speed_max = 9000.0
motor_time_constant = 0.03
servo_angle_max = 0.6981
servo_rate_max = 13.09
"""
