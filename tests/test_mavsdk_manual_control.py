"""Manual control without an RC, driven by MAVSDK 4's manual_control plugin as its users fly PX4:
sticks streamed with ``set_manual_control_input`` (x, y, r -1..1, z 0..1 with 0.5 centred: MAVSDK
sends MANUAL_CONTROL x 1000), ``start_position_control`` (POSCTL), a pitch stick flying forward,
centred sticks holding; then ``start_altitude_control`` (ALTCTL) and full throttle climbing at
MPC_Z_VEL_MAX_UP. Every await has a timeout; the vehicle is always stopped.
"""

from __future__ import annotations

import asyncio
import math

import pytest

mavsdk = pytest.importorskip("mavsdk", minversion="4.0")

pytestmark = pytest.mark.sitl  # real SITL processes over UDP (tests/README.md)

from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.manual_control import ManualControlAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402

from mavsdk_support import autopilot, sdk_log, until  # noqa: E402
from test_gcs_tools import Sitl, pick_instance  # noqa: E402

PITCH = 0.45  # of the stick: past MPC_HOLD_DZ (0.1), 0.389 of the travel x MPC_VEL_MANUAL (10 m/s) = 3.89 m/s
FORWARD = (PITCH - 0.1) / 0.9 * 10.0


async def fly(instance: int, log: list[str]) -> dict:
    out: dict = {}
    async with autopilot(instance) as drone:
        telemetry, action, manual = TelemetryAsync(drone), ActionAsync(drone), ManualControlAsync(drone)

        async def healthy():
            h = await telemetry.health()
            return h.is_global_position_ok and h.is_home_position_ok

        await until("health", healthy)
        await asyncio.wait_for(action.set_takeoff_altitude(5.0), 5)
        await asyncio.wait_for(action.arm(), 10)
        await asyncio.wait_for(action.takeoff(), 10)

        async def up():
            p = await telemetry.position()
            return p.relative_altitude_m > 4.7 and await telemetry.flight_mode() == FlightMode.HOLD

        await until("takeoff to 5 m", up, timeout=60)
        log.append("at 5 m")
        stick = [0.0, 0.0, 0.5, 0.0]
        stop = asyncio.Event()

        async def joystick():  # 20 Hz of wall time, as MAVSDK's manual_control example sends
            while not stop.is_set():
                await asyncio.wait_for(manual.set_manual_control_input(*stick), 5)
                await asyncio.sleep(0.05)

        sender = asyncio.create_task(joystick())
        try:
            await asyncio.sleep(0.5)
            await asyncio.wait_for(manual.start_position_control(), 10)

            async def posctl():
                return await telemetry.flight_mode() == FlightMode.POSCTL

            await until("flight mode POSCTL", posctl)
            heading = math.radians((await telemetry.heading()).heading_deg)
            want = (FORWARD * math.cos(heading), FORWARD * math.sin(heading))
            stick[0] = PITCH

            async def forward():
                v = await telemetry.velocity_ned()
                ok = math.hypot(v.north_m_s - want[0], v.east_m_s - want[1]) < 0.1 and abs(v.down_m_s) < 0.1
                return v if ok else None

            v = await until("forward at 3.89 m/s on the pitch stick", forward, timeout=60)
            out["forward"] = (v.north_m_s, v.east_m_s, v.down_m_s)
            log.append(f"forward {out['forward']}")
            stick[0] = 0.0

            async def holding():
                v = await telemetry.velocity_ned()
                return math.sqrt(v.north_m_s ** 2 + v.east_m_s ** 2 + v.down_m_s ** 2) < 0.05

            await until("stopped on centred sticks", holding, timeout=60)
            out["mode"] = await telemetry.flight_mode()
            await asyncio.wait_for(manual.start_altitude_control(), 10)

            async def altctl():
                return await telemetry.flight_mode() == FlightMode.ALTCTL

            await until("flight mode ALTCTL", altctl)
            stick[2] = 1.0  # throttle full up: MPC_Z_VEL_MAX_UP

            async def climbing():
                v = await telemetry.velocity_ned()
                return v if abs(v.down_m_s + 2.0) < 0.1 else None

            out["climb"] = (await until("climbing at 2 m/s on full throttle", climbing, timeout=60)).down_m_s
            log.append(f"climb {out['climb']}")
            stick[2] = 0.5
        finally:
            stop.set()
            await asyncio.wait_for(sender, 5)
        await asyncio.wait_for(action.land(), 10)

        async def disarmed():
            return not await telemetry.armed()

        await until("disarm after landing", disarmed, timeout=60)
    return out


def test_mavsdk_manual_control_in_position_mode(tmp_path):
    n = pick_instance()
    sitl = Sitl(tmp_path, n, speed="4").start()
    log: list[str] = []
    with sdk_log() as sdk_lines:
        try:
            try:
                out = asyncio.run(asyncio.wait_for(fly(n, log), timeout=150))
            except Exception as exc:  # noqa: BLE001
                raise AssertionError(f"{type(exc).__name__}: {exc}\nsteps: {log}\nMAVSDK:\n" + "\n".join(sdk_lines)
                                     + f"\nvehicle:\n{sitl.output()}") from exc
        finally:
            sitl.stop()
    assert math.hypot(*out["forward"][:2]) == pytest.approx(FORWARD, abs=0.1)
    assert out["mode"] == FlightMode.POSCTL
    assert out["climb"] == pytest.approx(-2.0, abs=0.1)
    print(f"MAVSDK manual control: {tuple(round(c, 2) for c in out['forward'])} m/s on {PITCH} of pitch stick")
