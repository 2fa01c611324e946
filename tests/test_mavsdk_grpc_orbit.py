"""MAVSDK 3's (gRPC, ``mavsdk_grpc``) ``do_orbit`` example, flown as its users fly it against PX4: take
off, then orbit a centre 54 m from home (the example's 47.398036222362471, 8.5450146439425509) at
10 m radius and 2 m/s, 10 m above home, and watch for a minute.

PX4 (FlightTaskOrbit) first flies to the closest point of the circle, the way a goto flies, at
MPC_XY_CRUISE within MPC_ACC_HOR / MPC_JERK_AUTO, climbing to the circle's altitude on the way, and
starts orbiting once within 2 m of the circle. The time to reach the circle and the radius flown
afterwards are read from the vehicle's .tlog (ORBIT_EXECUTION_STATUS gives the orbit's start on the
vehicle's clock, GLOBAL_POSITION_INT of the GCS link the path). Every await has a timeout.
"""

from __future__ import annotations

import asyncio
import math

import pytest

pytestmark = pytest.mark.sitl  # real SITL processes over UDP (tests/README.md)

from gcs_scripts.tlog import Tlog  # noqa: E402
from test_gcs_tools import Sitl  # noqa: E402
from test_mavsdk_grpc import _first, _free_tcp_port, _until  # noqa: E402
from test_orbit import approach_time  # noqa: E402
from trisitl_foundation.geodesy import geodetic_to_ned  # noqa: E402
from trisitl.testing import free_instance  # noqa: E402

CENTRE = (47.398036222362471, 8.5450146439425509)  # MAVSDK's example
RADIUS, SPEED, HEIGHT = 10.0, 2.0, 10.0  # m, m/s, m above home
ORBIT_VEHICLE_S = 45.0  # s of vehicle time after the command
ON_CIRCLE_M = 2.0  # PX4's horizontal acceptance of the circle
RADIUS_TOL = 0.5  # m, once orbiting
ORBITING_FROM_S = 20.0  # s after the command: on the circle at speed (the example's first checks)


async def fly(instance: int, log: list[str]) -> dict:
    from mavsdk_grpc import System
    from mavsdk_grpc.action import OrbitYawBehavior
    from mavsdk_grpc.telemetry import FlightMode

    out: dict = {}
    drone = System(port=_free_tcp_port())
    await asyncio.wait_for(drone.connect(system_address=f"udpin://0.0.0.0:{14540 + instance}"), 30)
    try:

        async def healthy():
            h = await _first(drone.telemetry.health())
            return h.is_global_position_ok and h.is_home_position_ok

        await _until("health", healthy)
        home = await _first(drone.telemetry.home())
        out["home"] = (home.latitude_deg, home.longitude_deg, home.absolute_altitude_m)
        await asyncio.wait_for(drone.action.arm(), 10)
        await asyncio.wait_for(drone.action.takeoff(), 10)

        async def took_off():
            return (
                await _first(drone.telemetry.in_air())
                and await _first(drone.telemetry.flight_mode()) == FlightMode.HOLD
            )

        await _until("the takeoff to end in Hold", took_off)
        log.append("hovering")
        await asyncio.wait_for(
            drone.action.do_orbit(
                RADIUS,
                SPEED,
                OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                CENTRE[0],
                CENTRE[1],
                home.absolute_altitude_m + HEIGHT,
            ),
            10,
        )
        t0 = (await _first(drone.telemetry.attitude_euler())).timestamp_us * 1e-6
        log.append("orbiting")

        async def flown():
            return (await _first(drone.telemetry.attitude_euler())).timestamp_us * 1e-6 - t0 >= ORBIT_VEHICLE_S

        await _until("the orbit flown", flown, timeout=90)
        await asyncio.wait_for(drone.action.hold(), 10)
        log.append("held")
    finally:
        drone._stop_mavsdk_server()
    return out


def test_mavsdk_grpc_do_orbit_far_from_the_vehicle(tmp_path):
    pytest.importorskip("mavsdk_grpc")
    sitl = Sitl(tmp_path, free_instance(91, 99), speed="4").start()
    n = sitl.instance
    log: list[str] = []
    try:
        out = asyncio.run(asyncio.wait_for(fly(n, log), 200))
    except BaseException as exc:
        raise AssertionError(f"{exc!r}\nsteps: {log}\nvehicle output:\n{sitl.output()}") from exc
    finally:
        sitl.stop()
    origin = out["home"]
    cn, ce, _ = geodetic_to_ned(origin, CENTRE[0], CENTRE[1], origin[2])
    start, path = None, []
    with Tlog(sitl.tlog(), ["ORBIT_EXECUTION_STATUS", "GLOBAL_POSITION_INT"]) as msgs:
        for m in msgs:
            if m.get_type() == "ORBIT_EXECUTION_STATUS":
                start = m.time_usec * 1e-6 if start is None else start
            elif m.get_srcSystem() == 1 + n:
                pn, pe, _ = geodetic_to_ned(origin, m.lat * 1e-7, m.lon * 1e-7, origin[2])
                path.append((m.time_boot_ms * 1e-3, math.hypot(pn - cn, pe - ce), m.relative_alt * 1e-3))
    assert start is not None, "no ORBIT_EXECUTION_STATUS"
    before = [d for t, d, _ in path if t <= start]
    assert before and before[-1] > 40.0  # the example's centre is far from the hovering vehicle
    reached = next((t - start for t, d, _ in path if t > start and abs(d - RADIUS) < ON_CIRCLE_M), None)
    trace = [(round(t - start), round(d, 1), round(h, 1)) for t, d, h in path[::20] if t > start]
    assert reached is not None, f"never within {ON_CIRCLE_M:g} m of the circle: (s, m from the centre, m up) {trace}"
    allowed = approach_time(before[-1] - RADIUS)
    radii = [d for t, d, _ in path if start + ORBITING_FROM_S <= t <= start + ORBIT_VEHICLE_S - 1.0]
    heights = [h for t, _, h in path if start + ORBITING_FROM_S <= t <= start + ORBIT_VEHICLE_S - 1.0]
    print(
        f"MAVSDK 3 do_orbit {before[-1]:.1f} m from the centre: on the circle {reached:.1f} s after the "
        f"command (cruise allows {allowed:.1f} s); radius {min(radii):.2f} to {max(radii):.2f} m from "
        f"{ORBITING_FROM_S:g} s"
    )
    assert reached <= allowed + 1.0, reached  # + the link's latency at --speed 4
    assert len(radii) > 50
    assert max(abs(r - RADIUS) for r in radii) < RADIUS_TOL
    assert max(abs(h - HEIGHT) for h in heights) < 0.3
