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

from mavsdk_support import autopilot, fly_with_mavsdk, land_and_disarm, take_off, until, until_velocity  # noqa: E402

PITCH = 0.45  # of the stick: past MPC_HOLD_DZ (0.1), 0.389 of the travel x MPC_VEL_MANUAL (10 m/s) = 3.89 m/s
FORWARD = (PITCH - 0.1) / 0.9 * 10.0


async def fly(instance: int, log: list[str]) -> dict:
    out: dict = {}
    async with autopilot(instance) as drone:
        telemetry, action, manual = TelemetryAsync(drone), ActionAsync(drone), ManualControlAsync(drone)

        await take_off(telemetry, action, 5.0)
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

            out["forward"] = await until_velocity("forward at 3.89 m/s on the pitch stick", telemetry, *want)
            log.append(f"forward {out['forward']}")
            stick[0] = 0.0

            async def holding():
                v = await telemetry.velocity_ned()
                return math.sqrt(v.north_m_s**2 + v.east_m_s**2 + v.down_m_s**2) < 0.05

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
        await land_and_disarm(telemetry, action)
    return out


def test_mavsdk_manual_control_in_position_mode(tmp_path):
    # --speed 2: the sticks come at 20 Hz of wall time, and a stall of the client's loop longer than
    # COM_RC_LOSS_T (0.5 s of the vehicle's clock: 125 ms of wall time at --speed 4) on a loaded machine
    # is a manual-control loss, which PX4 answers with Return
    out = fly_with_mavsdk(tmp_path, fly, speed="2")
    assert math.hypot(*out["forward"][:2]) == pytest.approx(FORWARD, abs=0.1)
    assert out["mode"] == FlightMode.POSCTL
    assert out["climb"] == pytest.approx(-2.0, abs=0.1)
    print(f"MAVSDK manual control: {tuple(round(c, 2) for c in out['forward'])} m/s on {PITCH} of pitch stick")
