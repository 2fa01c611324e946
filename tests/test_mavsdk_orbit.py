"""Orbit driven by MAVSDK 4 (``action.do_orbit``), as a MAVSDK user orbits PX4: take off, orbit
10 m at 2 m/s around where the vehicle is (NaN centre and altitude), then Hold and land.

MAVSDK raises on a COMMAND_ACK that is not ACCEPTED (so its return is the ACK checked); its
telemetry has no Orbit flight mode (it shows PX4's POSCTL/ORBIT as POSCTL), so the mode, ORBIT_EXECUTION_STATUS
and the radius flown are
read from the vehicle's .tlog afterwards (HEARTBEAT, ORBIT_EXECUTION_STATUS, GLOBAL_POSITION_INT
of the GCS link). Every await has a timeout.
"""

from __future__ import annotations

import asyncio
import math

import pytest

mavsdk = pytest.importorskip("mavsdk", minversion="4.0")

pytestmark = pytest.mark.sitl  # real SITL processes over UDP (tests/README.md)

from mavsdk.asyncio.plugins.action import ActionAsync, ActionError, OrbitYawBehavior  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402

from gcs_scripts.tlog import Tlog  # noqa: E402
from mavsdk_support import autopilot, flown_with_mavsdk, land_and_disarm, until  # noqa: E402
from trisitl_foundation import px4_modes  # noqa: E402
from trisitl_foundation.geodesy import geodetic_to_ned  # noqa: E402

RADIUS, SPEED = 10.0, 2.0
ORBIT_VEHICLE_S = 25.0  # s of vehicle time orbiting: out to the circle, up to speed, then more than a lap's half
SETTLED_S = 12.0  # s after the command: on the circle at speed (in-process: 8 s)


async def fly(instance: int, log: list[str]) -> dict:
    out: dict = {}
    async with autopilot(instance) as drone:
        telemetry, action = TelemetryAsync(drone), ActionAsync(drone)

        async def healthy():
            h = await telemetry.health()
            return h.is_global_position_ok and h.is_home_position_ok

        await until("health ok", healthy)
        await asyncio.wait_for(action.arm(), 10)
        await asyncio.wait_for(action.takeoff(), 10)

        async def hold():
            return await telemetry.flight_mode() == FlightMode.HOLD and await telemetry.in_air()

        await until("the takeoff to end in Hold", hold)
        log.append("hovering")
        try:  # a bad radius: refused, MAVSDK raises with the ACK's result
            await asyncio.wait_for(
                action.do_orbit(0.0, SPEED, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, math.nan, math.nan, math.nan),
                10,
            )
            out["radius 0"] = "accepted"
        except ActionError as exc:
            out["radius 0"] = str(exc)
        await asyncio.wait_for(
            action.do_orbit(RADIUS, SPEED, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, math.nan, math.nan, math.nan),
            10,
        )
        t0 = (await asyncio.wait_for(telemetry.attitude_euler(), 5)).timestamp_us * 1e-6
        log.append("orbiting")

        async def orbited():
            t = (await telemetry.attitude_euler()).timestamp_us * 1e-6
            return t - t0 >= ORBIT_VEHICLE_S

        await until("the orbit flown", orbited, timeout=60)
        out["mode while orbiting"] = await telemetry.flight_mode()
        await asyncio.wait_for(action.hold(), 10)
        await land_and_disarm(telemetry, action)
        log.append("landed")
    return out


def test_mavsdk_do_orbit(tmp_path):
    out, sitl, n = flown_with_mavsdk(tmp_path, fly, timeout=120)
    assert "denied" in out["radius 0"].lower(), out["radius 0"]
    assert out["mode while orbiting"] == FlightMode.POSCTL  # MAVSDK shows PX4's POSCTL/ORBIT as POSCTL

    orbit_mode = px4_modes.custom_mode("ORBIT")
    in_orbit = False
    status, positions = [], []
    with Tlog(sitl.tlog(), ["HEARTBEAT", "ORBIT_EXECUTION_STATUS", "GLOBAL_POSITION_INT"]) as log_msgs:
        for m in log_msgs:
            kind = m.get_type()
            if kind == "HEARTBEAT" and m.get_srcSystem() == 1 + n:
                in_orbit = in_orbit or m.custom_mode == orbit_mode
            elif kind == "ORBIT_EXECUTION_STATUS":
                status.append(m)
            elif kind == "GLOBAL_POSITION_INT" and m.get_srcSystem() == 1 + n:
                positions.append((m.time_boot_ms * 1e-3, m.lat * 1e-7, m.lon * 1e-7))
    assert in_orbit, "no HEARTBEAT in POSCTL/ORBIT"
    assert status, "no ORBIT_EXECUTION_STATUS"
    c, t_start, t_end = status[0], status[0].time_usec * 1e-6, status[-1].time_usec * 1e-6
    radii = []
    for t, lat, lon in positions:
        if t_start + SETTLED_S <= t <= t_end:
            dn, de, _ = geodetic_to_ned((c.x * 1e-7, c.y * 1e-7, c.z), lat, lon, c.z)
            radii.append(math.hypot(dn, de))
    assert all(s.radius == RADIUS and s.frame == 0 for s in status)
    assert len(status) >= 2 * ORBIT_VEHICLE_S * 0.8  # 2 Hz while orbiting
    assert len(radii) > 50
    err = max(abs(r - RADIUS) for r in radii)
    assert err < 0.5, err
    print(f"MAVSDK orbit: radius error {err:.3f} m over {len(radii)} positions")
