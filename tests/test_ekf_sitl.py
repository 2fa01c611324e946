"""Flying on sensors: the SITL pair with the plant's default sensor noise and the
autopilot on its EKF, over loopback UDP."""

import math

import pytest
from pymavlink import mavutil

from gcs_scripts.vehicle import mavlink
from trisitl_foundation.geodesy import LocalFrame
from trisitl_foundation.hil import DEFAULT_HOME
from trisitl.testing import SitlPair

pytestmark = pytest.mark.sitl  # real SITL processes over UDP (tests/README.md)


class NoisyPair(SitlPair):
    def command(self):
        return super().command() + ["--sensor-noise", "default", "--seed", "7", "--estimator", "ekf"]


def test_takeoff_goto_and_land_on_the_ekf_with_default_noise(tmp_path):
    p = NoisyPair(tmp_path)
    v = p.start(60)
    try:
        es = v.wait("ESTIMATOR_STATUS")
        assert es.flags & mavlink.ESTIMATOR_ATTITUDE and es.flags & mavlink.ESTIMATOR_POS_HORIZ_ABS
        v.arm()
        v.takeoff()
        v.wait_mode("HOLD", 60)
        home = v.wait("HOME_POSITION")
        # goto 4 m north at the same height (DO_REPOSITION, global, as QGC's "go to location")
        lat, lon, _ = LocalFrame((home.latitude * 1e-7, home.longitude * 1e-7, home.altitude * 1e-3)).to_geodetic(
            4.0, 0.0, 0.0
        )
        gp = v.wait("GLOBAL_POSITION_INT")
        v.master.mav.command_int_send(
            v.target_system,
            1,
            mavlink.MAV_FRAME_GLOBAL_INT,
            mavlink.MAV_CMD_DO_REPOSITION,
            0,
            0,
            -1,
            0,
            0,
            math.nan,
            int(lat * 1e7),
            int(lon * 1e7),
            gp.alt * 1e-3,
        )
        ack = v.wait("COMMAND_ACK", lambda m: m.command == mavlink.MAV_CMD_DO_REPOSITION)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        t0 = v.wait("LOCAL_POSITION_NED").time_boot_ms
        v.wait("LOCAL_POSITION_NED", lambda m: m.time_boot_ms > t0 + 8000, timeout=60)
        m = v.wait("LOCAL_POSITION_NED")
        assert math.dist((m.x, m.y), (4.0, 0.0)) < 0.5  # the estimate is where the vehicle was sent
        v.land()
        v.wait_disarmed(120)
    finally:
        out = p.stop()
    # ground truth from the flight log: it flew, it landed near the goto point (GPS error included)
    log = mavutil.mavlink_connection(str(p.tlog))
    frame = LocalFrame(DEFAULT_HOME)
    top, last = 0.0, None
    while True:
        g = log.recv_match(type="HIL_STATE_QUATERNION")
        if g is None:
            break
        last = frame.to_ned(g.lat * 1e-7, g.lon * 1e-7, g.alt * 1e-3)
        top = min(top, last[2])
    assert top < -2.0, out[-2000:]
    assert math.dist(last[:2], (4.0, 0.0)) < 0.3  # RTK GPS (0.85 cm per axis) and the landing's own drift
    assert abs(last[2]) < 0.05


def test_a_short_mission_on_the_ekf_with_default_noise(tmp_path):
    """The example mission (takeoff, waypoints, land) flown on the EKF and the default sensors, checked
    against the plant's ground truth from the .tlog."""
    from pathlib import Path

    from trisitl.flight_checks import assert_no_failsafe
    from trisitl.testing import Sitl

    plan = Path(__file__).resolve().parents[1] / "examples" / "mission_test.plan"
    with Sitl(tmp_path, sensor_noise="default", seed=3, params={"TRI_ESTIMATOR": 1}, home=plan) as sitl:
        flight = sitl.fly_mission(plan)
    flight.assert_items_reached()
    dev = flight.assert_max_path_deviation(0.3)  # measured 0.07 m (seed 3)
    landed = flight.assert_landed_within(0.1)  # measured 0.01 m
    assert_no_failsafe(flight)
    print(f"mission on the EKF: max path deviation {dev.max_m:.3f} m, landed {landed:.3f} m from the plan")
