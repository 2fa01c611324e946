"""Fleets: ``trisitl run --count N`` (PX4's SITL port layout, one ground-station port for every vehicle),
the harness's leased blocks of instances, the waits that share the cores; three vehicles flown to three
points at once from MAVSDK and from MAVProxy (docs/sitl.md, "Several vehicles")."""

from __future__ import annotations

import asyncio
import math
import os
import socket
import threading
import time

import pytest

from mavproxy_helpers import say, start_mavproxy, stop_mavproxy
from trisitl import launcher
from trisitl_foundation import cpu
from trisitl_foundation.geodesy import geodetic_to_ned, ned_to_geodetic
from trisitl_foundation.hil import DEFAULT_HOME, ports_for
from trisitl_foundation.mavlink_io import PeerWait
from trisitl.testing import Sitl, instance_ports, reserve_instances

COUNT = 3
ALT = 3.0  # m above home
# where each vehicle goes, metres north and east of its own home (homes are 5 m apart, east)
TARGETS = [(4.0, 0.0), (0.0, 3.0), (-4.0, 0.0)]
REACHED_M = 0.3


# ------------------------------------------------------------------ the layout
def test_port_layout_is_px4s_and_every_gcs_link_reaches_the_shared_port():
    for n in (0, 1, 7, 42):
        p = ports_for(n)
        assert (p.system_id, p.plant, p.gcs_local, p.api_local, p.api_remote) == (
            n + 1,
            4560 + n,
            18570 + n,
            14580 + n,
            14540 + n,
        )
        assert p.gcs_remote == 14550  # every instance, as PX4's GCS link (px4-rc.mavlink: no -o)
        assert p.gcs_own == 14550 + n  # and a port of its own (what --instance N offered before fleets)
    assert ports_for(0).gcs_remotes == (14550,)  # one vehicle: exactly what it always sent to
    assert ports_for(3).gcs_remotes == (14550, 14553)
    assert ports_for(3, 0).gcs_remotes == (14553,)  # --gcs-port 0: the own port only (the test harness)
    assert ports_for(3, 14560).gcs_remotes == (14560, 14553)
    # what the harness leases for an instance: its own ports, never the shared 14550
    assert 14550 not in instance_ports(5) and 14555 in instance_ports(5)


def test_fleet_homes_on_a_line_and_from_a_file(tmp_path):
    args = launcher.build_args(["--count", "3", "--spacing", "7"])
    homes = launcher.fleet_homes(args)
    assert homes[0] is None  # the plant's default: PX4's home
    for i, h in enumerate(homes[1:], start=1):
        lat, lon, alt = (float(v) for v in h.split(","))
        n, e, d = geodetic_to_ned(DEFAULT_HOME, lat, lon, alt)
        assert (n, e, d) == pytest.approx((0.0, 7.0 * i, 0.0), abs=0.01)
    f = tmp_path / "homes.txt"
    f.write_text("# lat,lon,alt\n47.1,8.1,400\n\n-33.9,151.2,10  # Sydney\n")
    args = launcher.build_args(["--count", "2", "--homes", str(f)])
    assert launcher.fleet_homes(args) == ["47.1,8.1,400", "-33.9,151.2,10"]
    with pytest.raises(ValueError, match="2 homes for 3"):
        launcher.fleet_homes(launcher.build_args(["--count", "3", "--homes", str(f)]))
    with pytest.raises(ValueError, match="within 0..200"):
        launcher.fleet_homes(launcher.build_args(["--count", "3", "--instance", "199"]))
    assert launcher.run(launcher.build_args(["--count", "0"])) == 2


def test_fleet_commands_and_summary():
    args = launcher.build_args(["--count", "2", "--instance", "4", "--speed", "max", "--gcs-port", "14560"])
    plant, auto = launcher.commands(args, 5, "47.1,8.1,400", "/tmp/s/instance-5")
    assert plant[plant.index("--instance") + 1] == "5" and "--home=47.1,8.1,400" in plant
    assert auto[auto.index("--gcs-port") + 1] == "14560" and auto[auto.index("--state-dir") + 1] == "/tmp/s/instance-5"
    assert "--busy-poll" not in plant + auto  # max speed no longer spins by default
    assert auto[auto.index("--ulog-dir") + 1] == os.path.join("logs", "instance5")  # each vehicle's ULog its own
    _, single = launcher.commands(launcher.build_args(["--instance", "5"]), 5)
    assert "--ulog-dir" not in single  # one vehicle: LOG_DIR/YYYY-MM-DD/ itself
    text = launcher.connect_help(4, 2, 14560, [None, "47.1,8.1,400"])
    assert "udpin:127.0.0.1:14560" in text and "vehicle N" in text
    for sysid, own, api, sim in ((5, 14554, 14544, 4564), (6, 14555, 14545, 4565)):
        assert f"{sysid:9d}  {sysid - 1:8d}  {own:12d}  {api:15d}  {sim:9d}" in text
    single = launcher.connect_help(0)
    assert "udpin:127.0.0.1:14550" in single and "udpin://0.0.0.0:14540" in single  # unchanged for one vehicle


def test_fleet_pairs_are_pinned_one_core_each_pair():
    cpus = cpu.available()
    args = launcher.build_args(["--count", "3", "--instance", "4"])
    for n in (4, 5, 6):
        plant, auto = launcher.commands(args, n)
        core = cpus[n % len(cpus)]
        assert plant[plant.index("--cpu") + 1] == auto[auto.index("--cpu") + 1] == str(core)  # the pair together
    for argv in (["--count", "1"], ["--count", "3", "--pin", "off"]):  # one vehicle alone: a core each, spinning
        plant, auto = launcher.commands(launcher.build_args(argv), 0)
        assert "--cpu" not in plant + auto
    plant, auto = launcher.commands(launcher.build_args(["--pin", "on", "--instance", "1"]), 1)
    assert plant[plant.index("--cpu") + 1] == str(cpus[1 % len(cpus)])
    plant, auto = launcher.commands(launcher.build_args(["--count", "2", "--pin", str(cpus[-1])]), 7)
    assert plant[plant.index("--cpu") + 1] == auto[auto.index("--cpu") + 1] == str(cpus[-1])
    with pytest.raises(SystemExit):
        launcher.build_args(["--pin", "4096"])
    with pytest.raises(ValueError, match="--cpu 4096"):
        cpu.pin(4096)


def test_xdist_workers_pairs_on_cores_of_their_own(tmp_path, monkeypatch):
    from trisitl.testing import SitlPair

    monkeypatch.setenv("PYTEST_XDIST_WORKER", "gw1")
    monkeypatch.setenv("PYTEST_XDIST_WORKER_COUNT", "4")
    cmd = SitlPair(tmp_path, instance=30).command()
    assert cmd[cmd.index("--pin") + 1] == str(cpu.cpu_for(1))
    assert "--pin" not in SitlPair(tmp_path, instance=30, count=3).command()  # a fleet: pinned per vehicle (auto)
    monkeypatch.setenv("PYTEST_XDIST_WORKER", "gw0")
    monkeypatch.setenv("PYTEST_XDIST_WORKER_COUNT", "1")
    assert "--pin" not in SitlPair(tmp_path, instance=30).command()  # one worker: its pair alone, spinning


def test_pinned_peer_wait_blocks_at_once():
    """Confined to one core (its peer pinned with it) a wait never spins: one look, then a blocking poll."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    before = os.sched_getaffinity(0)
    try:
        os.sched_setaffinity(0, {min(before)})
        w = PeerWait([rx])
        assert w.pinned and w.spin == 0.0
        assert not w.wait(0.01) and w.blocked == 1 and w.spun == 0
        tx.sendto(b"x", rx.getsockname())
        assert w.wait(1.0) and w.spun == 1  # already readable: the first look finds it
        w.close()
    finally:
        os.sched_setaffinity(0, before)
        rx.close()
        tx.close()


def test_leased_blocks_are_consecutive_and_apart():
    with reserve_instances(3) as a, reserve_instances(3) as b:
        ia = set(range(a.instance, a.instance + 3))
        ib = set(range(b.instance, b.instance + 3))
        assert not ia & ib
        pa = {p for n in ia for p in instance_ports(n)}
        pb = {p for n in ib for p in instance_ports(n)}
        assert not pa & pb


def test_peer_wait_returns_on_a_datagram_and_times_out():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for busy in (False, True):
            w = PeerWait([rx], busy=busy)
            assert not w.wait(0.01)
            tx.sendto(b"x", rx.getsockname())
            assert w.wait(1.0) and w.ready[0][0] == rx.fileno()
            rx.recv(10)
            w.close()
        w = PeerWait([rx])
        n = w.runnable()
        assert n is None or n >= 1  # this process runs
        w.close()
    finally:
        rx.close()
        tx.close()


# ------------------------------------------------------------------- flights
def _targets(sitl):
    """(lat, lon, alt AMSL) of each vehicle's point, from its own home."""
    out = []
    for v, (n, e) in zip(sitl.vehicles, TARGETS):
        home = v.gcs.home
        assert home is not None
        out.append((*ned_to_geodetic(home, n, e, 0.0)[:2], home[2] + ALT))
    return out


def _settled(v, target, seconds: float = 1.0, timeout: float = 120.0):
    """Until vehicle ``v`` (its own ground station, pymavlink) has stayed within REACHED_M of ``target``
    (lat, lon, alt) for ``seconds`` of its clock; returns the distance."""
    home = v.gcs.home
    goal = geodetic_to_ned(home, *target)
    hp = v.gcs.vehicle.last.get("HOME_POSITION")
    since = None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        # 30 s: after a long flight by another client this station was silent, and the vehicle forgot it as a
        # peer (10 s); its next HEARTBEAT (1 Hz while it waits) brings the telemetry back
        m = v.gcs.vehicle.wait("LOCAL_POSITION_NED", timeout=30, what=f"vehicle {v.system_id}'s LOCAL_POSITION_NED")
        p = (m.x - hp.x, m.y - hp.y, m.z - hp.z)
        d = math.dist(p, goal)
        t = m.time_boot_ms * 1e-3
        if d > REACHED_M:
            since = None
        elif since is None:
            since = t
        elif t - since >= seconds:
            return d
    raise AssertionError(f"vehicle {v.system_id} never held {goal} (last {p}, {d:.2f} m)")


def _output(sitl) -> str:
    try:
        return "\n".join(sitl.output_path.read_text(errors="replace").splitlines()[-30:])
    except OSError:
        return ""


def _fleet(tmp_path) -> Sitl:
    return Sitl(tmp_path, count=COUNT, speed="4", startup_timeout=120).start()


async def _fly_mavsdk(url: str, sysids: list[int], targets, log: list[str]) -> dict:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    from mavsdk_support import until

    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        await asyncio.wait_for(sdk.add_any_connection(url), 10)

        async def all_seen():
            systems = await sdk.get_systems()
            ids = {}
            for s in systems:
                ids[await asyncio.wait_for(s.get_system_id(), 5)] = s
            return ids if set(sysids) <= set(ids) else None

        systems = await until("every vehicle of the fleet on one connection", all_seen, timeout=60)
        log.append(f"systems {sorted(systems)}")

        async def fly(sysid, target):
            drone = systems[sysid]
            telemetry, action = TelemetryAsync(drone), ActionAsync(drone)

            async def healthy():
                h = await telemetry.health()
                return h.is_global_position_ok and h.is_home_position_ok

            await until(f"{sysid} healthy", healthy, timeout=60)
            await asyncio.wait_for(action.set_takeoff_altitude(ALT), 10)
            await asyncio.wait_for(action.arm(), 10)
            await asyncio.wait_for(action.takeoff(), 10)

            async def held():
                return await telemetry.flight_mode() == FlightMode.HOLD and await telemetry.in_air()

            await until(f"{sysid} takeoff done", held, timeout=90)
            log.append(f"{sysid} up")
            await asyncio.wait_for(action.goto_location(*target, 0.0), 10)
            log.append(f"{sysid} goto")
            return sysid

        return {"flown": await asyncio.gather(*(fly(s, t) for s, t in zip(sysids, targets)))}


@pytest.mark.sitl
@pytest.mark.timeout(300)
def test_mavsdk_flies_three_vehicles_to_three_points_at_once(tmp_path):
    pytest.importorskip("mavsdk", minversion="4.0")
    sitl = _fleet(tmp_path)
    log: list[str] = []
    try:
        targets = _targets(sitl)
        sysids = [v.system_id for v in sitl.vehicles]
        assert sysids == [sitl.instance + 1 + i for i in range(COUNT)]
        url = f"udpin://0.0.0.0:{sitl.ports.gcs_own}"  # the fleet's shared ground-station port
        try:
            r = asyncio.run(asyncio.wait_for(_fly_mavsdk(url, sysids, targets, log), timeout=200))
        except Exception as exc:  # noqa: BLE001 - report the steps and the vehicles' output
            raise AssertionError(f"{type(exc).__name__}: {exc}\nsteps: {log}\n{_output(sitl)}") from exc
        assert r["flown"] == sysids
        distances = [_settled(v, t) for v, t in zip(sitl.vehicles, targets)]
        assert all(d <= REACHED_M for d in distances)
        assert sitl.alive()
    finally:
        sitl.stop()


@pytest.mark.sitl
@pytest.mark.timeout(300)
def test_mavproxy_flies_three_vehicles_to_three_points_at_once(tmp_path):
    from gcs_scripts.vehicle import Deadline

    sitl = _fleet(tmp_path)
    out: list[str] = []
    proc = None
    try:
        targets = _targets(sitl)
        proc = start_mavproxy(f"udpin:127.0.0.1:{sitl.ports.gcs_own}", tmp_path, out)
        deadline = Deadline(60)
        while not all(f"Detected vehicle {v.system_id}:1" in "\n".join(out) for v in sitl.vehicles):
            assert proc.poll() is None, "\n".join(out)
            deadline.left("MAVProxy to see every vehicle")
            time.sleep(0.2)
        for v in sitl.vehicles:  # each addressed by its system id: arm, take off
            say(proc, f"vehicle {v.system_id}")
            say(proc, "arm throttle")
            say(proc, f"takeoff {ALT:g}")
        for v in sitl.vehicles:  # MAVProxy's 'takeoff 3' sends 3 m AMSL: below home, so MIS_TAKEOFF_ALT
            v.gcs.vehicle.wait("HEARTBEAT", lambda m: m.base_mode & 128, 60, f"vehicle {v.system_id} armed")
            v.gcs.vehicle.wait_takeoff(90)  # in the air, in Hold
        for v, (lat, lon, alt) in zip(sitl.vehicles, targets):  # PX4's reposition: where to go now
            say(proc, f"vehicle {v.system_id}")
            say(proc, f"long DO_REPOSITION -1 1 0 nan {lat:.7f} {lon:.7f} {alt:.2f}")
        # COMMAND_LONG carries latitude and longitude as float32 (about 0.4 m here): reached within that
        distances = []
        for v, t in zip(sitl.vehicles, targets):
            distances.append(_settled(v, _as_float32(t)))
        assert all(d <= REACHED_M for d in distances)
        said = "\n".join(out)
        assert said.count("Set vehicle") == 2 * COUNT
        assert sitl.alive()
    except Exception as exc:
        raise AssertionError(
            f"{exc}\nMAVProxy said:\n" + "\n".join(out[-40:]) + f"\nvehicles:\n{_output(sitl)}"
        ) from exc
    finally:
        stop_mavproxy(proc)
        sitl.stop()


def _as_float32(target):
    import struct

    lat, lon = struct.unpack("<2f", struct.pack("<2f", target[0], target[1]))
    return (lat, lon, target[2])


def test_a_peer_that_paces_itself_is_waited_for_without_spinning(monkeypatch):
    """Datagrams every few milliseconds (a plant at --speed 1): after one look the wait spins only
    SPIN_SHORT and sleeps through the gaps; datagrams already there (lockstep at --speed max) keep the
    long spin of an uncontended machine."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        w = PeerWait([rx])
        if w.pinned:
            pytest.skip("confined to one core: a wait never spins")
        monkeypatch.setattr(w, "runnable", lambda: 1)  # an uncontended machine
        for _ in range(2 * PeerWait.SAMPLE_EVERY):  # every datagram already there
            tx.sendto(b"x", rx.getsockname())
            assert w.wait(1.0)
            rx.recv(10)
        assert w.spin == PeerWait.SPIN_LONG and w.paced == 0
        stop = threading.Event()

        def paced():
            while not stop.is_set():
                time.sleep(0.004)  # --speed 1's 250 Hz
                tx.sendto(b"x", rx.getsockname())

        sender = threading.Thread(target=paced, daemon=True)
        sender.start()
        try:
            for _ in range(2 * PeerWait.SAMPLE_EVERY):
                assert w.wait(1.0)
                rx.recv(10)
        finally:
            stop.set()
            sender.join(1.0)
        assert w.spin == PeerWait.SPIN_SHORT and w.paced >= 1 and w.contended == 0
        w.close()
    finally:
        rx.close()
        tx.close()
