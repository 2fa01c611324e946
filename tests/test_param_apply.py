"""Parameters set after the start reach what was built from them, in-process as over MAVLink: the
flight stack subscribes to the parameter store (autopilot/flight_stack.py) and rebuilds the controller
and the navigator's limits when one of the parameters it read changes, whoever changed it."""

from __future__ import annotations

import math

import pytest

from autopilot.system.modes import Mode
from autopilot.system.params import ParamStore
from test_no_flip import TILT_MARGIN, Watch, hovering


def test_reads_records_what_a_block_read_and_costs_nothing_after():
    p = ParamStore(1.0)
    with p.reads() as used:
        p["TRI_KX"], p.get_int("TRI_RESOLVER")
    assert used == {"TRI_KX", "TRI_RESOLVER"}
    p["MPC_XY_CRUISE"]
    assert used == {"TRI_KX", "TRI_RESOLVER"} and type(p.values) is dict


def test_subscribers_hear_every_change_once_and_not_a_set_to_the_same_value():
    p, heard = ParamStore(1.0), []
    p.subscribe(lambda name, value: heard.append((name, value)))
    default = p["MPC_XY_CRUISE"]
    p.set("MPC_XY_CRUISE", default)
    p.set("MPC_XY_CRUISE", default + 1.0)
    p.set("MPC_XY_CRUISE", default + 1.0)
    assert heard == [("MPC_XY_CRUISE", default + 1.0)]


def test_gains_set_in_flight_reach_the_controller_keeping_the_integrator(airframe):
    v = hovering(airframe)
    stack = v.stack
    chi = stack.controller.position.chi
    assert "TRI_KX" in stack._built_from and "MPC_TILTMAX_AIR" in stack._built_from
    v.params.set("TRI_KX", 5.0)
    assert stack.controller.position.k_x == 5.0
    assert stack.controller.position.chi == chi
    before = stack.controller
    v.params.set(
        "MPC_XY_CRUISE", v.params["MPC_XY_CRUISE"] + 1.0
    )  # read where it is used, at every step: nothing rebuilt
    assert stack.controller is before


@pytest.mark.parametrize("tilt_deg, acc", [(20.0, 6.0), (30.0, 10.0)])
def test_a_tilt_limit_lowered_in_flight_holds_on_a_30_m_goto(airframe, tilt_deg, acc):
    """MPC_TILTMAX_AIR set after the start bounds the next manoeuvre: a 30 m goto at MPC_ACC_HOR
    (6 m/s^2 asks 31 deg, 10 m/s^2 45 deg) flies within it and the no-flip margin (measured: peaks
    23.0 and 33.7 deg; with the limit not reaching the controller 33.6 and 43.7 deg)."""
    v = hovering(airframe, MPC_ACC_HOR=acc, MPC_XY_VEL_MAX=10.0, MPC_XY_CRUISE=10.0)
    v.params.set("MPC_TILTMAX_AIR", tilt_deg)
    assert math.degrees(v.stack.controller.position.envelope.tilt_max) == pytest.approx(tilt_deg)
    here = v.commander.estimate.position
    watch = Watch()
    assert v.commander.nav_commands.reposition((here[0] + 30.0, here[1], here[2]), None, None).ok
    v.run(12.0, watch)
    assert v.commander.mode is Mode.HOLD
    assert watch.tilt < tilt_deg + TILT_MARGIN, watch.summary()
    assert watch.tilt > tilt_deg - 3.0, watch.summary()  # the limit is what bounds it, not a gentle goto
