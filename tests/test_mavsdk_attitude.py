"""Offboard attitude and body-frame velocity driven by MAVSDK 4 (native binding), as MAVSDK users fly
PX4: ``offboard.set_attitude`` (roll, pitch, yaw deg and thrust 0..1: SET_ATTITUDE_TARGET with the
body rates ignored), then ``offboard.set_velocity_body`` (SET_POSITION_TARGET_LOCAL_NED in
MAV_FRAME_BODY_NED), asserting the attitude and velocity flown from MAVSDK's telemetry.

The thrust for 10 deg of roll at constant height is the hover thrust / cos(10 deg), the hover thrust
being the weight over the maximum collective thrust (0.456 for Table 1's airframe, docs/sitl.md).
Every await has a timeout; the vehicle is always stopped.
"""

from __future__ import annotations

import asyncio
import math

import pytest

mavsdk = pytest.importorskip("mavsdk", minversion="4.0")

pytestmark = pytest.mark.sitl  # real SITL processes over UDP (tests/README.md)

from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync, VelocityBodyYawspeed  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402

from mavsdk_support import autopilot, fly_with_mavsdk, land_and_disarm, take_off, until, until_velocity  # noqa: E402

from autopilot.control.envelope import max_collective_thrust  # noqa: E402
from trisitl_foundation.airframe import load_airframe  # noqa: E402

ROLL_DEG, YAW_DEG = 10.0, 60.0
FORWARD = 2.0  # m/s, body x


def _angle_error(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


async def fly(instance: int, log: list[str]) -> dict:
    af = load_airframe()
    hover = af.weight / max_collective_thrust(af)
    out: dict = {}
    async with autopilot(instance) as drone:
        telemetry, action, offboard = TelemetryAsync(drone), ActionAsync(drone), OffboardAsync(drone)

        await take_off(telemetry, action, 5.0)
        log.append("at 5 m")
        attitude = Attitude(ROLL_DEG, 0.0, YAW_DEG, hover / math.cos(math.radians(ROLL_DEG)))
        await asyncio.wait_for(offboard.set_attitude(attitude), 5)
        await asyncio.wait_for(offboard.start(), 15)

        async def rolled():
            if await telemetry.flight_mode() != FlightMode.OFFBOARD:
                return None
            a = await telemetry.attitude_euler()
            ok = abs(a.roll_deg - ROLL_DEG) < 0.5 and _angle_error(a.yaw_deg, YAW_DEG) < 1.0
            return a if ok else None

        att = await until("10 deg of roll at 60 deg of heading", rolled, period=0.02)
        out["roll_deg"], out["yaw_deg"] = att.roll_deg, att.yaw_deg
        log.append(f"roll {att.roll_deg:.2f} yaw {att.yaw_deg:.2f}")
        await asyncio.wait_for(offboard.set_velocity_body(VelocityBodyYawspeed(FORWARD, 0.0, 0.0, 0.0)), 5)
        want = (FORWARD * math.cos(math.radians(YAW_DEG)), FORWARD * math.sin(math.radians(YAW_DEG)))

        out["velocity"] = await until_velocity("2 m/s forward along the 60 deg heading", telemetry, *want)
        out["mode"] = await telemetry.flight_mode()
        log.append(f"velocity {out['velocity']}")
        await asyncio.wait_for(offboard.stop(), 15)
        await land_and_disarm(telemetry, action)
    return out


def test_mavsdk_offboard_attitude_then_body_velocity(tmp_path):
    out = fly_with_mavsdk(tmp_path, fly)
    assert out["roll_deg"] == pytest.approx(ROLL_DEG, abs=0.5) and _angle_error(out["yaw_deg"], YAW_DEG) < 1.0
    assert out["mode"] == FlightMode.OFFBOARD
    print(
        f"MAVSDK offboard attitude: roll {out['roll_deg']:.2f} deg, yaw {out['yaw_deg']:.2f} deg; "
        f"body velocity {tuple(round(c, 2) for c in out['velocity'])} m/s"
    )
