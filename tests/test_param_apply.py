"""Parameters set after the start reach what was built from them, in both shells: the flight stack
subscribes to the parameter store (autopilot/flight_stack.py) and rebuilds the controller (gains,
resolver, envelope) and the navigator's limits when one of the parameters it read changes, whoever
changed it: a call in-process (SimulatedVehicle) or a ground station's PARAM_SET through the real
AutopilotNode's handler (socket-less links, tests/fuzz_harness.py). A parameter that takes effect at the
next start (``ParamDef.reboot``: the EKF's EKF2_*, TRI_ESTIMATOR, SDLOG_*) changes nothing built."""

from __future__ import annotations

import copy
import math

import pytest

from autopilot.mavlink.gcs_links import Peer
from autopilot.mavlink.params_protocol import int32_to_float_bytes
from autopilot.system.modes import Mode
from autopilot.system.params import INT32, ParamStore
from fuzz_harness import PEERS, FuzzedVehicle
from test_no_flip import TILT_MARGIN, Watch, hovering
from trisitl_foundation.mavlink_io import mavlink


class NodeVehicle:
    """The AutopilotNode's flight stack flown on the plant, taken off and holding; ``set`` is a ground
    station's PARAM_SET through the node's own handler (an INT32 in PX4's bytewise encoding)."""

    def __init__(self, airframe, state_dir, **params):
        self.fuzzed = FuzzedVehicle(airframe, state_dir)
        self.node, self.v = self.fuzzed.node, self.fuzzed.v
        for name, value in params.items():
            self.set(name, value)
        self.fuzzed.take_off()

    def set(self, name: str, value: float) -> None:
        node = self.node
        if node.params.definition(name).kind == INT32:
            wire, ptype = int32_to_float_bytes(int(value)), mavlink.MAV_PARAM_TYPE_INT32
        else:
            wire, ptype = float(value), mavlink.MAV_PARAM_TYPE_REAL32
        msg = mavlink.MAVLink_param_set_message(node.sysid, 1, name.encode(), wire, ptype)
        msg._header = mavlink.MAVLink_header(msg.id, srcSystem=255, srcComponent=190)
        node.gcs.outbox.clear()
        node.links.handlers["PARAM_SET"](msg, Peer("gcs", node.gcs, PEERS[0]))
        echoed = [m.param_value for m in node.gcs.outbox if m.get_type() == "PARAM_VALUE" and m.param_id == name]
        assert echoed and echoed[0] == pytest.approx(wire), f"PARAM_SET {name} {value} not taken"


@pytest.fixture
def node_vehicle(airframe, tmp_path):
    return NodeVehicle(airframe, tmp_path / "state")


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


def test_a_param_set_over_mavlink_reaches_the_controller_and_the_navigator(node_vehicle):
    """The node's PARAM_SET goes through the same store and flight stack: rebuilt as in-process."""
    n = node_vehicle
    stack = n.node.stack
    chi, shaper = stack.controller.position.chi, stack.commander.navigator.shaper
    n.set("TRI_KX", 5.0)
    assert stack.controller.position.k_x == 5.0 and stack.controller.position.chi == chi
    n.set("MPC_TILTMAX_AIR", 25.0)
    assert math.degrees(stack.controller.position.envelope.tilt_max) == pytest.approx(25.0)
    n.set("MPC_ACC_HOR", 4.0)  # the navigator's shaped-setpoint limits
    assert shaper is stack.commander.navigator.shaper and shaper.a_xy == pytest.approx(4.0)
    before = stack.controller
    n.set("MIS_TAKEOFF_ALT", 4.0)  # read where it is used: nothing rebuilt
    assert stack.controller is before


def test_a_parameter_for_the_next_start_changes_nothing_built(ekf_hover_snapshot, node_vehicle):
    """EKF2_PREDICT_US (reboot): the running EKF keeps its configuration, the controller is not rebuilt;
    the node says when it takes effect."""
    v = copy.deepcopy(ekf_hover_snapshot)
    ekf, controller, period = v.estimator, v.stack.controller, v.estimator.cfg.predict_period
    v.params.set("EKF2_PREDICT_US", 4000)
    assert v.estimator is ekf and ekf.cfg.predict_period == period and v.stack.controller is controller
    n = node_vehicle
    controller = n.node.stack.controller
    n.set("EKF2_PREDICT_US", 4000)
    n.v.run(0.1)  # (what the vehicle says is collected as it flies)
    assert n.node.stack.controller is controller
    assert "EKF2_PREDICT_US takes effect at the next start" in n.v.texts()


@pytest.mark.parametrize(
    "shell, tilt_deg, acc",
    [("SimulatedVehicle", 20.0, 6.0), ("SimulatedVehicle", 30.0, 10.0), ("AutopilotNode", 30.0, 10.0)],
)
def test_a_tilt_limit_lowered_in_flight_holds_on_a_30_m_goto(airframe, tmp_path, shell, tilt_deg, acc):
    """MPC_TILTMAX_AIR set after the start bounds the next manoeuvre: a 30 m goto at MPC_ACC_HOR
    (6 m/s^2 asks 31 deg, 10 m/s^2 45 deg) flies within it and the no-flip margin (measured: peaks
    23.0 and 33.7 deg; with the limit not reaching the controller 33.6 and 43.7 deg), set in-process
    or by PARAM_SET to the node."""
    limits = {"MPC_ACC_HOR": acc, "MPC_XY_VEL_MAX": 10.0, "MPC_XY_CRUISE": 10.0}
    if shell == "SimulatedVehicle":
        v = hovering(airframe, **limits)
        v.params.set("MPC_TILTMAX_AIR", tilt_deg)
    else:
        n = NodeVehicle(airframe, tmp_path / "state", **limits)
        n.set("MPC_TILTMAX_AIR", tilt_deg)
        v = n.v
    assert math.degrees(v.stack.controller.position.envelope.tilt_max) == pytest.approx(tilt_deg)
    here = v.commander.estimate.position
    watch = Watch()
    assert v.commander.nav_commands.reposition((here[0] + 30.0, here[1], here[2]), None, None).ok
    v.run(12.0, watch)
    assert v.commander.mode is Mode.HOLD
    assert watch.tilt < tilt_deg + TILT_MARGIN, watch.summary()
    assert watch.tilt > tilt_deg - 3.0, watch.summary()  # the limit is what bounds it, not a gentle goto


def test_an_ekf_noise_parameter_changed_in_flight_reaches_the_filter_and_keeps_its_state(airframe):
    """EKF2_BARO_NOISE and TRI_EKF_GYR_ND set mid-flight (in-process): the running filter fuses the barometer
    with the new sigma and predicts with the new gyro density at once, its state and covariance kept (no
    reset, no new filter); a reboot parameter (EKF2_HGT_REF) is left for the next start."""
    import copy

    from trisitl.headless import SimulatedVehicle

    from flight_helpers import take_off

    v = take_off(SimulatedVehicle(airframe, estimator="ekf", sensor_noise="default", seed=3), settle=2.0)
    ekf = v.estimator
    cfg, core, P = ekf.cfg, ekf.core, ekf.core.P.copy()
    assert (cfg.baro_noise, cfg.gyro_noise) == (0.3, 2.9e-4)  # the declared defaults
    twin = copy.deepcopy(v)  # the same flight, the parameters left alone
    v.params.set("EKF2_BARO_NOISE", 1.2)
    v.params.set("TRI_EKF_GYR_ND", 1.0e-3)
    assert ekf.cfg is cfg and ekf.core is core and (ekf.core.P == P).all()  # taken in place, nothing reset
    assert (cfg.baro_noise, cfg.gyro_noise) == (1.2, 1.0e-3)
    assert ekf.core._Q_rate[6] == pytest.approx(1.0e-6)  # the gyro's block of Q per second: the density squared
    for flight in (v, twin):
        flight.run(2.0)

    # the barometer fused with the new sigma: its test ratio over its innovation squared is 1 / (gate^2 S), and
    # S = H P H' + sigma^2 / n grew by (1.2 / 0.3)^2 = 16 less the filter's own height variance's share
    def per_innovation(f):
        return f.estimator.test_ratio["baro"] / f.estimator.innovation["baro"] ** 2

    assert 12.0 < per_innovation(twin) / per_innovation(v) < 16.0
    # the gyro's larger density: the attitude's variance grows faster than the twin's; the estimate still good
    assert v.estimator.core.P[6, 6] > twin.estimator.core.P[6, 6]
    assert abs(v.estimator.estimate(v.time).position[2] - v.plant.state.position[2]) < 0.3
    v.params.set("EKF2_HGT_REF", 0)
    assert v.estimator.cfg.height_reference == 1  # at the next start
