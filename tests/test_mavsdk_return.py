"""A return chosen by RTL_TYPE, set by MAVSDK's Param plugin as PX4's integration tests set it
(``tester.set_rtl_type(6)``), then flown: MAVSDK 4 native (``mavsdk``), the vehicle at ``--speed 4``.

RTL_TYPE 6 (PX4's "home if the battery allows, else a rally point"; this battery reports no time remaining,
so PX4's closest of home and the rally points, those near home included) is accepted; 7, no PX4 value, is
refused and the value stays 6. A rally point 10 m north of home, the vehicle 8 m north: Return lands at the
rally point, which RTL_TYPE 0 would leave to home (PX4 counts a rally point within 10 m of home as home's).
Every await has a timeout; the vehicle is always stopped.
"""

from __future__ import annotations

import asyncio
import math

import pytest

mavsdk = pytest.importorskip("mavsdk", minversion="4.0")

pytestmark = pytest.mark.sitl  # real SITL processes over UDP (tests/README.md)

from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402

from mavsdk_support import autopilot, fly_with_mavsdk, take_off, until  # noqa: E402
from trisitl_foundation.geodesy import geodetic_to_ned, ned_to_geodetic  # noqa: E402

ALT = 3.0  # m above home
RALLY_N, HOLD_N = 10.0, 8.0  # m north of home
RALLY_POINT, FRAME_GLOBAL_RELATIVE_ALT_INT, MISSION_TYPE_RALLY = 5100, 6, 2


async def fly(instance: int, log: list[str]) -> dict:
    result: dict = {}
    async with autopilot(instance) as drone:
        telemetry, action, param, raw = (
            TelemetryAsync(drone),
            ActionAsync(drone),
            ParamAsync(drone),
            MissionRawAsync(drone),
        )
        await asyncio.wait_for(param.set_param_int("RTL_TYPE", 6), 15)
        result["rtl_type"] = await asyncio.wait_for(param.get_param_int("RTL_TYPE"), 10)
        try:
            await asyncio.wait_for(param.set_param_int("RTL_TYPE", 7), 15)
            result["seven"] = "accepted"
        except (mavsdk.asyncio.plugins.param.ParamError, asyncio.TimeoutError) as exc:
            result["seven"] = f"refused: {exc}"
        result["after_seven"] = await asyncio.wait_for(param.get_param_int("RTL_TYPE"), 10)
        log.append(f"RTL_TYPE {result['rtl_type']}, 7 {result['seven']}")

        await take_off(telemetry, action, ALT)
        home = await asyncio.wait_for(telemetry.home(), 5)
        origin = (home.latitude_deg, home.longitude_deg, home.absolute_altitude_m)
        lat, lon, _ = ned_to_geodetic(origin, RALLY_N, 0.0, 0.0)
        rally = MissionItem(
            0,
            FRAME_GLOBAL_RELATIVE_ALT_INT,
            RALLY_POINT,
            0,
            1,
            0.0,
            0.0,
            0.0,
            0.0,
            round(lat * 1e7),
            round(lon * 1e7),
            0.0,
            MISSION_TYPE_RALLY,
        )
        await asyncio.wait_for(raw.upload_rally_points([rally]), 15)
        log.append("rally point uploaded")

        lat, lon, _ = ned_to_geodetic(origin, HOLD_N, 0.0, 0.0)
        await asyncio.wait_for(action.goto_location(lat, lon, origin[2] + ALT, 0.0), 10)

        async def there():
            p = await telemetry.position()
            n, e, _ = geodetic_to_ned(origin, p.latitude_deg, p.longitude_deg, origin[2])
            return math.hypot(n - HOLD_N, e) < 0.3

        await until(f"the goto {HOLD_N:g} m north", there, timeout=60)
        await asyncio.wait_for(action.return_to_launch(), 10)
        log.append("return")

        async def disarmed():
            return not await telemetry.armed()

        await until("the landing and disarm", disarmed, timeout=90)
        p = await asyncio.wait_for(telemetry.position(), 5)
        result["landed"] = geodetic_to_ned(origin, p.latitude_deg, p.longitude_deg, origin[2])[:2]
    return result


def test_rtl_type_set_by_mavsdk_param_plugin_and_flown(tmp_path):
    r = fly_with_mavsdk(tmp_path, fly, timeout=240.0)
    assert r["rtl_type"] == 6
    assert r["seven"].startswith("refused") and r["after_seven"] == 6, r
    n, e = r["landed"]
    assert math.hypot(n - RALLY_N, e) < 0.5, r  # the rally point, not home
