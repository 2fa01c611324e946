"""Follow-me driven by MAVSDK 4's follow_me plugin, as a MAVSDK user flies PX4's Follow Me: the
configuration set through FLW_TGT_* (MAVSDK reads them when the plugin starts and sets what
changed), take off, ``start()`` (PX4's AUTO/FOLLOW_TARGET), a target moved north along a line at
SPEED on the vehicle's clock (MAVSDK sends it as FOLLOW_TARGET, position only, and again every
second), then ``stop()`` (Hold) and land.

The following distance is read from the vehicle's .tlog afterwards (GLOBAL_POSITION_INT of the
GCS link against the target's line at the same vehicle time). Every await has a timeout.
"""

from __future__ import annotations

import asyncio
import math
import random

import pytest

mavsdk = pytest.importorskip("mavsdk", minversion="4.0")

pytestmark = pytest.mark.sitl  # real SITL processes over UDP (tests/README.md)

from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.follow_me import Config, FollowMeAsync, FollowMeError, TargetLocation  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402

from gcs_scripts.tlog import Tlog  # noqa: E402
from mavsdk_support import autopilot, flown_with_mavsdk, land_and_disarm, take_off, until  # noqa: E402
from trisitl_foundation import px4_modes  # noqa: E402
from trisitl_foundation.geodesy import geodetic_to_ned, ned_to_geodetic  # noqa: E402

SPEED = 2.0  # m/s north, the target's
DISTANCE, HEIGHT = 6.0, 8.0  # FLW_TGT_DST (not the default 8: MAVSDK must set it), FLW_TGT_HT
FOLLOW_VEHICLE_S = 30.0  # s of vehicle time following
SETTLED_S = 18.0  # s after start(): climbed, caught up and steady (in-process: 14 s)
SEND_PERIOD = 0.1  # s wall between target locations (MAVSDK sends each at once)
DISTANCE_PX4 = 8.0  # m, FLW_TGT_DST of PX4's streaming test


async def fly(instance: int, log: list[str]) -> dict:
    out: dict = {}
    async with autopilot(instance) as drone:
        telemetry, action, follow = TelemetryAsync(drone), ActionAsync(drone), FollowMeAsync(drone)
        await take_off(telemetry, action, 2.5)
        log.append("hovering")
        config = Config(
            follow_height_m=HEIGHT,
            follow_distance_m=DISTANCE,
            responsiveness=0.5,
            altitude_mode=Config.FollowAltitudeMode.CONSTANT,
            max_tangential_vel_m_s=5.0,
            follow_angle_deg=180.0,
        )
        await asyncio.wait_for(follow.set_config(config), 20)
        got = await asyncio.wait_for(follow.get_config(), 5)
        out["config"] = (got.follow_distance_m, got.follow_height_m, got.responsiveness)
        home = await asyncio.wait_for(telemetry.home(), 5)
        origin = (home.latitude_deg, home.longitude_deg, home.absolute_altitude_m)
        pos = await asyncio.wait_for(telemetry.position(), 5)
        here = geodetic_to_ned(origin, pos.latitude_deg, pos.longitude_deg, pos.absolute_altitude_m)
        n0, e0 = here[0] + DISTANCE, here[1]  # the target starts DISTANCE ahead (north) of the vehicle
        t0 = (await asyncio.wait_for(telemetry.attitude_euler(), 5)).timestamp_us * 1e-6

        def target(t: float) -> TargetLocation:
            lat, lon, _ = ned_to_geodetic(origin, n0 + SPEED * (t - t0), e0, 0.0)
            return TargetLocation(lat, lon, home.absolute_altitude_m, SPEED, 0.0, 0.0)

        try:  # before start() MAVSDK keeps the location, says NOT_ACTIVE, and sends it from start() on
            await asyncio.wait_for(follow.set_target_location(target(t0)), 5)
        except FollowMeError as exc:
            out["before start"] = exc.result
        await asyncio.wait_for(follow.start(), 10)

        async def active():  # MAVSDK: once a HEARTBEAT shows AUTO/FOLLOW_TARGET
            return await follow.is_active()

        out["active"] = await until("follow-me active", active)
        log.append("following")
        out["line"] = (origin, n0, e0, t0)
        while True:
            t = (await asyncio.wait_for(telemetry.attitude_euler(), 5)).timestamp_us * 1e-6
            if t - t0 >= FOLLOW_VEHICLE_S:
                break
            await asyncio.wait_for(follow.set_target_location(target(t)), 5)
            await asyncio.sleep(SEND_PERIOD)
        out["mode while following"] = await asyncio.wait_for(telemetry.flight_mode(), 5)
        await asyncio.wait_for(follow.stop(), 10)

        async def held():
            return await telemetry.flight_mode() == FlightMode.HOLD

        await until("Hold after stop()", held)
        await land_and_disarm(telemetry, action)
        log.append("landed")
    return out


def test_mavsdk_follow_me(tmp_path):
    out, sitl, n = flown_with_mavsdk(tmp_path, fly, timeout=180)
    assert out["config"] == pytest.approx((DISTANCE, HEIGHT, 0.5))
    assert out["before start"].name == "NOT_ACTIVE"
    assert out["active"] and out["mode while following"] == FlightMode.FOLLOW_ME

    origin, n0, e0, t0 = out["line"]
    follow_mode = px4_modes.custom_mode("AUTO_FOLLOW_TARGET")
    following = False
    distances, heights = [], []
    with Tlog(sitl.tlog(), ["HEARTBEAT", "GLOBAL_POSITION_INT"]) as log_msgs:
        for m in log_msgs:
            if m.get_srcSystem() != 1 + n:
                continue
            if m.get_type() == "HEARTBEAT":
                following = following or m.custom_mode == follow_mode
            elif following:
                t = m.time_boot_ms * 1e-3
                if t0 + SETTLED_S <= t <= t0 + FOLLOW_VEHICLE_S:
                    pn, pe, _ = geodetic_to_ned(origin, m.lat * 1e-7, m.lon * 1e-7, origin[2])
                    distances.append(math.hypot(n0 + SPEED * (t - t0) - pn, e0 - pe))
                    heights.append(m.relative_alt * 1e-3)
    assert following, "no HEARTBEAT in AUTO/FOLLOW_TARGET"
    assert len(distances) > 50
    err = max(abs(d - DISTANCE) for d in distances)
    assert err < 0.5, err  # the target's reports reach the vehicle a little late: 2 m/s times the latency
    assert max(abs(h - HEIGHT) for h in heights) < 0.2
    print(
        f"MAVSDK follow-me: distance error {err:.3f} m (mean {sum(distances) / len(distances) - DISTANCE:+.3f} m) "
        f"over {len(distances)} positions"
    )


# PX4's test_follow_target_streaming (test/mavsdk_tests/autopilot_tester_follow_me.py, straight_line_test):
# a target starting where the vehicle is, reported at 1 Hz with 1 m of position noise (0.1 m/s of velocity
# noise), the follow angle changed by set_config at these samples, each checked from 10 samples later on.
ANGLE_CHANGES = {5: 180.0, 20: 0.0, 35: 45.0, 55: -45.0}
SAMPLES = 75
PX4_TOLERANCE_M = 11.0  # PX4's test
# here, the worst over the four angles with the velocity reported: 3.7 to 3.9 m over the wire (in-process
# 3.7 m). The position-only case (the target's course from 1 Hz noisy positions) is flown in-process
# (tests/test_follow.py, test_follow_angle_changes_as_px4_streaming_test), and FOLLOW_TARGET without a
# velocity is read there message by message (test_follow_target_message_and_refusals)
TOLERANCE_M = 5.0


def noise(count: int, std: float) -> tuple[float, float, float]:
    """PX4's test's deterministic noise: a generator seeded with the update count."""
    rng = random.Random(count)
    return rng.gauss(0.0, std), rng.gauss(0.0, std), rng.gauss(0.0, std)


async def streaming(instance: int, log: list[str]) -> dict:
    out: dict = {"checks": []}
    async with autopilot(instance) as drone:
        telemetry, action, follow = TelemetryAsync(drone), ActionAsync(drone), FollowMeAsync(drone)
        await take_off(telemetry, action, 10.0)
        log.append("hovering")
        home = await asyncio.wait_for(telemetry.home(), 5)
        origin = (home.latitude_deg, home.longitude_deg, home.absolute_altitude_m)

        async def here():
            pv = await asyncio.wait_for(telemetry.position_velocity_ned(), 5)
            return pv.position.north_m, pv.position.east_m

        async def now():
            return (await asyncio.wait_for(telemetry.attitude_euler(), 5)).timestamp_us * 1e-6

        target = list(await here())
        await asyncio.wait_for(follow.start(), 10)

        async def active():
            return await follow.is_active()

        await until("follow-me active", active)
        log.append("following")
        config = Config(
            follow_height_m=10.0,
            follow_distance_m=8.0,
            responsiveness=0.1,
            altitude_mode=Config.FollowAltitudeMode.CONSTANT,
            max_tangential_vel_m_s=15.0,
            follow_angle_deg=0.0,
        )
        angle, check_from, count = None, min(ANGLE_CHANGES) + 10, 0
        for i in range(SAMPLES):
            drone_ne = await here()
            if i in ANGLE_CHANGES:
                angle = config.follow_angle_deg = ANGLE_CHANGES[i]
                await asyncio.wait_for(follow.set_config(config), 20)
                check_from = i + 10
            if i >= check_from:
                out["checks"].append(
                    (
                        i,
                        angle,
                        drone_ne[0] - target[0],
                        drone_ne[1] - target[1],
                        (await asyncio.wait_for(telemetry.position(), 5)).relative_altitude_m,
                    )
                )
            if i > min(ANGLE_CHANGES):
                target[0] += 2.0  # 2 m/s north, at 1 Hz
                count += 1
            pn = noise(count, 1.0)
            lat, lon, _ = ned_to_geodetic(origin, target[0] + pn[0], target[1] + pn[1], 0.0)
            vel = noise(count, 0.1)
            if i > min(ANGLE_CHANGES):
                vel = (vel[0] + 2.0, vel[1], vel[2])
            await asyncio.wait_for(
                follow.set_target_location(TargetLocation(lat, lon, home.absolute_altitude_m + pn[2], *vel)), 5
            )

            sent = await now()

            async def next_sample(sent=sent):  # 1 s of the vehicle's clock after the report, as PX4's test sleeps its
                return await now() >= sent + 1.0  # period after each (a slow set_config delays, never bunches)

            await until("the next sample", next_sample, period=0.02)
        await asyncio.wait_for(follow.stop(), 10)
        await land_and_disarm(telemetry, action)
        log.append("landed")
    return out


def test_mavsdk_follow_target_streaming_angles(tmp_path):
    """PX4's test_follow_target_streaming over the wire: after each set_config angle change the vehicle
    sits at FLW_TGT_DST from the target at FLW_TGT_FA from its course (0 ahead, 180 behind, 45 front
    right, -45 front left), 10 m above home."""
    out, _, _ = flown_with_mavsdk(tmp_path, lambda n, log: streaming(n, log), timeout=300)
    worst: dict = {}
    offsets: dict = {}  # per angle: (first, last) check's (north, east) offset from the target
    for i, angle, dn, de, alt in out["checks"]:
        en, ee = DISTANCE_PX4 * math.cos(math.radians(angle)), DISTANCE_PX4 * math.sin(math.radians(angle))
        err = max(abs(dn - en), abs(de - ee))
        worst[angle] = max(worst.get(angle, 0.0), err)
        offsets[angle] = (offsets.get(angle, ((round(dn, 1), round(de, 1)),))[0], (round(dn, 1), round(de, 1)))
        assert abs(alt - 10.0) <= 1.5, (i, alt)
        assert err < PX4_TOLERANCE_M, (i, angle, dn, de)
    print(
        "MAVSDK follow-me streaming, worst offset error per angle (m):",
        {a: round(e, 2) for a, e in worst.items()},
        "offsets (first, last check):",
        offsets,
    )
    assert len(worst) == len(ANGLE_CHANGES)
    assert max(worst.values()) < TOLERANCE_M, worst
