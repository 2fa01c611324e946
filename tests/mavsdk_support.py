"""What the MAVSDK tests share: connecting the way a MAVSDK user does, polling with a timeout, and
keeping MAVSDK's own log for a failure report. Every await has a timeout."""

from __future__ import annotations

import asyncio
import contextlib
import time

import mavsdk
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

STEP_TIMEOUT = 30.0  # s wall for any one step


async def until(what: str, probe, timeout: float = STEP_TIMEOUT, period: float = 0.05):
    """Poll ``probe()`` (async, returns a value or None/False) until it returns something truthy, or fail."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        last = await asyncio.wait_for(probe(), timeout=5.0)
        if last:
            return last
        await asyncio.sleep(period)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


@contextlib.asynccontextmanager
async def autopilot(instance: int):
    """MAVSDK as a ground station on the vehicle's API port (udpin 14540 + instance); yields the system."""
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        await asyncio.wait_for(sdk.add_any_connection(f"udpin://0.0.0.0:{14540 + instance}"), 10)
        drone = await asyncio.wait_for(sdk.first_autopilot(timeout_s=20.0), 25)
        assert drone is not None, "no autopilot found by MAVSDK"
        yield drone


@contextlib.contextmanager
def sdk_log(keep: int = 40):
    """MAVSDK's own log lines while the block runs (the last ``keep``), for a failure report; not printed."""
    lines: list[str] = []

    def on_line(level, message, file, line):
        lines.append(f"[{level.name}] {message}")
        del lines[:-keep]
        return True

    mavsdk.log_subscribe(on_line)
    try:
        yield lines
    finally:
        mavsdk.log_unsubscribe()


def run_flight(sitl, flight, instance: int, timeout: float) -> dict:
    """``asyncio.run(flight(instance, log))`` within ``timeout`` s, then stop ``sitl`` whatever happened; a
    failure is reported with the steps logged, MAVSDK's own log and the vehicle's output."""
    log: list[str] = []
    with sdk_log() as sdk_lines:
        try:
            try:
                return asyncio.run(asyncio.wait_for(flight(instance, log), timeout=timeout))
            except Exception as exc:  # noqa: BLE001 - report with the steps, MAVSDK's log and the vehicle output
                raise AssertionError(f"{type(exc).__name__}: {exc}\nsteps: {log}\nMAVSDK:\n" + "\n".join(sdk_lines)
                                     + f"\nvehicle:\n{sitl.output()}") from exc
        finally:
            sitl.stop()


async def land_and_disarm(action, telemetry) -> None:
    """Land, and wait for the auto-disarm."""
    await asyncio.wait_for(action.land(), 10)

    async def disarmed():
        return not await telemetry.armed()

    await until("disarm after landing", disarmed, timeout=60)
