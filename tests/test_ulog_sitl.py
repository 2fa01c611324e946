"""The ULog flight log of a real SITL pair (``trisitl run --speed 4``: a short log, and a pair that idles
cheaply while its log is downloaded), over the wire: a flight (arm,
takeoff, a parameter change, land) leaves one .ulg under LOG_DIR/YYYY-MM-DD/; pyulog reads it (the
flight's commands, STATUSTEXTs and parameter change in it); LOG_REQUEST_LIST lists it with its size on
disk; pymavlink's LOG_* download (as QGroundControl's) and ``mavftp`` (MAVProxy's ``ftp``) under
/fs/microsd/log/ get it byte-identical, and so do MAVSDK 4's ``log_files`` and ``ftp`` and MAVProxy's
``log download``.
Every wait has a timeout and the vehicle is always stopped."""

from __future__ import annotations

import asyncio
import os
import time

import pytest

from test_gcs_tools import Sitl, pick_instance

pytestmark = pytest.mark.sitl  # real SITL processes over UDP (tests/README.md)
pyulog = pytest.importorskip("pyulog")

os.environ.setdefault("MAVLINK20", "1")


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    from gcs_scripts.vehicle import Vehicle

    tmp = tmp_path_factory.mktemp("ulogsitl")
    sitl = Sitl(tmp, pick_instance(), speed="4").start()
    v = Vehicle(f"udpin:127.0.0.1:{14550 + sitl.instance}", timeout=30)
    try:
        v.connect(timeout=60, alive=sitl.alive)
        v.wait_healthy(timeout=60, alive=sitl.alive)
        v.arm()
        v.takeoff()
        v.wait_mode("HOLD", timeout=60)
        v.param_set("MPC_XY_CRUISE", 4.0)
        v.pump(1.0)
        v.land()
        v.wait_disarmed(timeout=90)
        v.pump(1.5)  # the disarm's flush
    except BaseException:
        sitl.stop()
        raise
    finally:
        v.close()
    yield sitl
    sitl.stop()


def _the_ulog(sitl):
    logs = sorted(sitl.log_dir.glob("*/*.ulg"))
    assert len(logs) == 1, (logs, sitl.output())
    return logs[0]


def test_one_ulog_per_flight_read_by_pyulog(flown):
    from pyulog import ULog

    path = _the_ulog(flown)
    assert path.parent.name.count("-") == 2 and len(path.stem) == 8 and path.stem.count("_") == 2
    u = ULog(str(path))
    texts = [m.message for m in u.logged_messages]
    assert texts[0] == "Armed" and "Disarmed (landed)" in texts
    assert [name for _, name, _ in u.changed_parameters] == ["MPC_XY_CRUISE"]
    d = {x.name: x.data for x in u.data_list}
    cmds = set(int(c) for c in d["vehicle_command"]["command"])
    assert {400, 22, 21} <= cmds  # COMPONENT_ARM_DISARM, NAV_TAKEOFF, NAV_LAND
    assert max(-d["vehicle_local_position"]["z"]) > 2.0  # the takeoff to MIS_TAKEOFF_ALT 2.5 m


def test_log_request_list_and_ftp_list_the_ulog(flown):
    from pymavlink import mavutil
    from pymavlink.mavftp import MAVFTP

    path = _the_ulog(flown)
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14550 + flown.instance}", source_system=254)
    try:
        hb = m.wait_heartbeat(timeout=10)
        assert hb is not None
        sysid = m.target_system
        m.mav.log_request_list_send(sysid, 1, 0, 0xFFFF)
        e = m.recv_match(type="LOG_ENTRY", blocking=True, timeout=10)
        assert e is not None and (e.id, e.num_logs, e.size) == (0, 1, path.stat().st_size)
        ftp = MAVFTP(m, sysid, 1)
        day = path.parent.name
        ret = ftp.cmd_list(["/fs/microsd/log"])
        assert ret.error_code == 0 and [x.name for x in ftp.list_result if x.is_dir] == [day]
        ret = ftp.cmd_list([f"/fs/microsd/log/{day}"])
        assert ret.error_code == 0
        assert [(x.name, x.size_b) for x in ftp.list_result if not x.is_dir] == [(path.name, path.stat().st_size)]
    finally:
        m.close()


def test_pymavlink_log_download_and_mavftp_get_it_byte_identical(flown, tmp_path):
    from pymavlink import mavutil
    from pymavlink.mavftp import MAVFTP

    from test_log_ftp_sitl import download_log

    path = _the_ulog(flown)
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14550 + flown.instance}", source_system=253)
    try:
        assert m.wait_heartbeat(timeout=10) is not None
        data, _ = download_log(m, m.target_system, 0, path.stat().st_size)
        assert data == path.read_bytes()
        ftp = MAVFTP(m, m.target_system, 1)
        local = tmp_path / "got.ulg"
        ftp.cmd_get([f"/fs/microsd/log/{path.parent.name}/{path.name}", str(local)])
        ret = ftp.process_ftp_reply("OpenFileRO", timeout=60)
        assert ret.error_code == 0, ret
        assert local.read_bytes() == path.read_bytes()
    finally:
        m.close()


def test_mavsdk_log_files_downloads_it_byte_identical(flown, tmp_path):
    pytest.importorskip("mavsdk", minversion="4.0")
    from mavsdk.asyncio.plugins.ftp import FtpAsync
    from mavsdk.asyncio.plugins.log_files import LogFilesAsync

    from mavsdk_support import autopilot, sdk_log

    path = _the_ulog(flown)

    async def run() -> tuple[list, bytes]:
        async with autopilot(flown.instance) as drone:
            logs = LogFilesAsync(drone)
            entries = await asyncio.wait_for(logs.get_entries(), 30)
            target = tmp_path / "downloaded.ulg"
            async for _result, _progress in logs.download_log_file(entries[0], str(target)):
                pass  # ends with SUCCESS, raises on a failure
            ftp = FtpAsync(drone)
            folder = f"/fs/microsd/log/{path.parent.name}"
            listing = await asyncio.wait_for(ftp.list_directory(folder), 30)
            got = tmp_path / "ftp"
            got.mkdir()
            async for _result, _progress in ftp.download(f"{folder}/{path.name}", str(got), True):
                pass
            same = await asyncio.wait_for(ftp.are_files_identical(str(got / path.name), f"{folder}/{path.name}"), 30)
            files = {e.name: e.size_bytes for e in listing.entries}
            return (
                [(e.id, e.size_bytes) for e in entries],
                target.read_bytes(),
                files,
                (got / path.name).read_bytes(),
                same,
            )

    t0 = time.monotonic()
    with sdk_log() as lines:
        try:
            entries, data, files, ftp_data, same = asyncio.run(asyncio.wait_for(run(), 180))
        except Exception as exc:
            raise AssertionError(f"{exc!r}; MAVSDK said:\n" + "\n".join(lines)) from exc
    assert entries == [(0, path.stat().st_size)]  # PX4's ids, from 0
    assert data == path.read_bytes()
    assert files == {path.name: path.stat().st_size} and ftp_data == path.read_bytes() and same is True
    print(f"\nMAVSDK log_files: {len(data)} bytes in {time.monotonic() - t0:.1f} s")


def test_mavproxy_log_list_and_download_it(flown, tmp_path):
    from test_log_ftp_sitl import MavProxy

    path = _the_ulog(flown)
    mp = MavProxy(14550 + flown.instance, 1 + flown.instance, tmp_path)
    try:
        mp.wait_for("Detected vehicle", 30)
        mp.send("log list")
        line = mp.wait_for("Log 0 ", 30)
        assert f"size {path.stat().st_size}" in line and "numLogs 1" in line
        target = tmp_path / "mavproxy.ulg"
        mp.send(f"log download 0 {target}")
        mp.wait_for("Finished downloading", 120)
        assert target.read_bytes() == path.read_bytes()
    finally:
        mp.stop()
