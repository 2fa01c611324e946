"""MAVLink 2 signing over the wire: a vehicle started with ``trisitl run --signing-key``, a signed
pymavlink client that flies it, an unsigned one that is refused, a replay and a forgery that change nothing
for the signed client; MAVProxy's ``signing setup`` against a vehicle without a key (docs/safety.md)."""

from __future__ import annotations

import math
import socket

import pytest

from gcs_scripts.vehicle import Deadline, GcsError, Vehicle, mavlink
from mavproxy_helpers import say, start_mavproxy, stop_mavproxy
from trisitl_foundation import signing
from trisitl_foundation.hil import ports_for
from trisitl.testing import SitlPair

pytestmark = pytest.mark.sitl  # real SITL processes over UDP (tests/README.md)

PASSPHRASE = "trisitl-signing-test"
KEY = signing.passphrase_key(PASSPHRASE)


def _wait_text(v: Vehicle, needle: str, seconds: float) -> str:
    deadline = Deadline(seconds)
    while True:
        for text in v.statustexts:
            if needle in text:
                return text
        v.recv(["__none__"], min(deadline.left(f"a STATUSTEXT with {needle!r}; got {v.statustexts[-5:]}"), 0.5))


def _refused(v: Vehicle, name: str, value: float) -> bool:
    """A PARAM_SET from ``v`` got no answer at all (the vehicle dropped it)."""
    try:
        v.param_set(name, value, timeout=1.0)
    except GcsError:
        return True
    return False


@pytest.mark.timeout(300)
def test_signed_client_flies_unsigned_replayed_and_forged_frames_refused(tmp_path):
    key_file = tmp_path / "key"
    key_file.write_text(PASSPHRASE + "\n")
    pair = SitlPair(tmp_path, speed="max", signing_key=key_file)
    v = pair.start(timeout=60)
    ports = ports_for(pair.instance)
    plain = Vehicle(f"udpout:127.0.0.1:{ports.gcs_local}", source_system=254, timeout=10)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert signing.was_signed(v.last["HEARTBEAT"])  # the vehicle signs what it sends
        before = v.param_get("MIS_TAKEOFF_ALT")
        # an unsigned ground station: nothing it sends gets through, not even an answer comes back
        plain.hello()
        assert _refused(plain, "MIS_TAKEOFF_ALT", before + 1.0)
        plain.master.mav.command_long_send(
            v.target_system, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0
        )
        # a replay: one signed frame (a PARAM_SET) sent twice; a forgery far ahead on the signed client's stream
        replayer = mavlink.MAVLink(None, 253, 190)
        signing.enable(replayer, KEY, signing.now_timestamp(), link_id=9)
        frame = mavlink.MAVLink_param_set_message(
            v.target_system, 1, b"MIS_TAKEOFF_ALT", before + 0.5, mavlink.MAV_PARAM_TYPE_REAL32
        ).pack(replayer)
        dest = ("127.0.0.1", ports.gcs_local)
        raw.sendto(frame, dest)
        raw.sendto(frame, dest)
        own = v.master.mav.signing
        forger = mavlink.MAVLink(None, 255, 190)
        signing.enable(forger, bytes(32 * [7]), own.timestamp + 3600 * signing.TICKS_PER_S, link_id=own.link_id)
        raw.sendto(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0, 3).pack(forger), dest)
        report = _wait_text(v, "Signing: refused", 30)
        assert "1 replayed" in _wait_text(v, "1 replayed", 30), report
        assert "1 forged" in _wait_text(v, "1 forged", 30)
        assert v.param_get("MIS_TAKEOFF_ALT") == pytest.approx(before + 0.5, abs=1e-6)  # the first copy counted
        assert not v.armed
        # the signed client, after all that: arm, take off, land
        v.arm()
        v.takeoff(math.nan)
        v.wait_takeoff(90, altitude=before + 0.5)
        v.land()
        v.wait_disarmed(120)
        assert v.signing_counters.refused() == 0  # and nothing the vehicle sent it was refused
        stored = (pair.state_dir / "signing.json").read_text()
        assert KEY.hex() in stored
    finally:
        raw.close()
        plain.close()
        out = pair.stop()
    assert "Traceback" not in out, out


def _until(out: list[str], needle: str, proc, seconds: float, v: Vehicle) -> None:
    """Until MAVProxy says ``needle``; ``v`` reads meanwhile (a socket left unread at --speed max overflows)."""
    deadline = Deadline(seconds)
    while needle not in "\n".join(out):
        assert proc.poll() is None, "\n".join(out[-30:])
        deadline.left(f"MAVProxy to say {needle!r}")
        v.pump(0.2)


@pytest.mark.timeout(240)
def test_mavproxy_signing_setup_then_only_signed_clients_count(tmp_path):
    pair = SitlPair(tmp_path, speed="max")
    v = pair.start(timeout=60)  # unsigned, listening on the vehicle's own ground-station port
    ports = ports_for(pair.instance)
    out: list[str] = []
    proc = start_mavproxy(f"udpout:127.0.0.1:{ports.gcs_local}", tmp_path, out, modules="signing,param")
    signed = None
    try:
        _until(out, f"Detected vehicle {v.target_system}:1", proc, 60, v)
        say(proc, f"signing setup {PASSPHRASE}")
        _until(out, "Setup signing key", proc, 30, v)
        _wait_text(v, "Signing: key set", 30)
        assert KEY.hex() in (pair.state_dir / "signing.json").read_text()
        _until(out, " parameters", proc, 60, v)  # MAVProxy has the parameter list (it knows the names)
        say(proc, "param set MIS_TAKEOFF_ALT 3.7")  # MAVProxy, now signing, is obeyed
        signed = Vehicle(f"udpout:127.0.0.1:{ports.gcs_local}", source_system=253, timeout=10, signing_key=KEY)
        signed.hello()
        signed.connect(30, hello=True)
        deadline = Deadline(30)
        while abs(signed.param_get("MIS_TAKEOFF_ALT") - 3.7) > 1e-6:
            deadline.left("MIS_TAKEOFF_ALT set by MAVProxy")
            signed.pump(0.2)
        assert _refused(v, "MIS_TAKEOFF_ALT", 4.2)  # the unsigned client no longer is
        assert signed.param_get("MIS_TAKEOFF_ALT") == pytest.approx(3.7, abs=1e-6)
    except Exception as exc:
        raise AssertionError(f"{exc}\nMAVProxy said:\n" + "\n".join(out[-40:])) from exc
    finally:
        if signed is not None:
            signed.close()
        stop_mavproxy(proc)
        pair.stop()


@pytest.mark.timeout(300)
def test_mavsdk_through_mavproxy_flies_a_signed_vehicle(tmp_path):
    """MAVSDK does not sign: MAVProxy in between signs what it forwards (its mavfwd_signing, on by default)."""
    pytest.importorskip("mavsdk", minversion="4.0")
    import asyncio

    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk_support import until
    from trisitl.testing import free_instance

    key_file = tmp_path / "key"
    key_file.write_text(PASSPHRASE + "\n")
    pair = SitlPair(tmp_path, speed="4", signing_key=key_file)
    v = pair.start(timeout=60)
    ports = ports_for(pair.instance)
    sdk_port = ports_for(free_instance()).api_remote  # a port of no vehicle
    out: list[str] = []
    # MAVProxy re-signs a forwarded frame by packing it anew under its own ids: give it MAVSDK's (245/190),
    # or the vehicle's answers go to MAVProxy's system id and MAVSDK ignores them (an arm() that times out)
    proc = start_mavproxy(
        f"udpout:127.0.0.1:{ports.gcs_local}",
        tmp_path,
        out,
        modules="signing",
        source_system=245,
        extra=(f"--out=udpout:127.0.0.1:{sdk_port}", "--source-component=190"),
    )
    steps: list[str] = []

    async def fly():
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as sdk:
            await asyncio.wait_for(sdk.add_any_connection(f"udpin://0.0.0.0:{sdk_port}"), 10)
            drone = await asyncio.wait_for(sdk.first_autopilot(timeout_s=30.0), 35)
            assert drone is not None, "no autopilot found by MAVSDK"
            telemetry, action = TelemetryAsync(drone), ActionAsync(drone)

            async def healthy():
                h = await telemetry.health()
                return h.is_global_position_ok and h.is_home_position_ok

            await until("health", healthy, 60)
            steps.append("healthy")
            await asyncio.wait_for(action.arm(), 20)
            steps.append("armed")
            await asyncio.wait_for(action.takeoff(), 20)
            await until("in air", telemetry.in_air, 60)
            steps.append("in air")
            await asyncio.wait_for(action.land(), 20)
            steps.append("landing")

    try:
        say(proc, f"signing key {PASSPHRASE}")  # first: the vehicle answers no unsigned heartbeat
        _until(out, "Setup signing key", proc, 30, v)
        _until(out, f"Detected vehicle {v.target_system}:1", proc, 60, v)
        asyncio.run(asyncio.wait_for(fly(), 240))
        assert steps == ["healthy", "armed", "in air", "landing"]
        assert signing.was_signed(v.wait("HEARTBEAT", timeout=10))
    except Exception as exc:
        raise AssertionError(f"{exc}\nsteps {steps}\nMAVProxy said:\n" + "\n".join(out[-40:])) from exc
    finally:
        stop_mavproxy(proc)
        pair.stop()
