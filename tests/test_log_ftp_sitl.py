"""Log download and MAVLink FTP over the wire, with the clients users have: a pymavlink LOG_* script (as
QGroundControl downloads: chunks, missing pieces re-requested), pymavlink's ``mavftp`` (MAVProxy's ``ftp``),
MAVSDK 4's ``log_files`` and ``ftp`` plugins. The bytes received must equal the log file's.

One vehicle (``trisitl run --speed 1``: nothing here needs simulated time to pass quickly, and a pair at
``--speed max`` keeps two cores busy for the module's minute) serves every test, with a finished 3 MB log of an earlier
flight beside the one it writes (log 1 and log 2: oldest first); the log being written is downloaded
too (the listed size is what a download gets). The download rates are printed (``-s``) for docs/ground-station.md.
Every wait has a timeout and the vehicle is always stopped.
"""

from __future__ import annotations

import asyncio
import os
import struct
import time
from pathlib import Path

import pytest

from test_gcs_tools import Sitl, pick_instance

pytestmark = pytest.mark.sitl  # real SITL processes over UDP (tests/README.md)

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

OLD_LOG_BYTES = 1_000_000  # a log of 11,000 LOG_DATA messages: long enough for the rates
OLD_START_US = 1_600_000_000_000_000  # 2020-09-13
ALL = 0xFFFFFFFF


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("logftp")
    sitl = Sitl(tmp, pick_instance(), speed="1", extra_args=["--log-serve", "tlog"])  # the .tlog recordings over LOG_*
    sitl.log_dir.mkdir()
    old = sitl.log_dir / f"2020-09-13_12-26-40_instance{sitl.instance}.tlog"
    old.write_bytes(struct.pack(">Q", OLD_START_US) + os.urandom(OLD_LOG_BYTES - 8))
    sitl.old_log = old
    sitl.start()
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(list(sitl.log_dir.glob("*.tlog"))) < 2:
            assert sitl.alive(), sitl.output()
            time.sleep(0.2)
        yield sitl
    finally:
        sitl.stop()


def _gcs(sitl: Sitl):
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14550 + sitl.instance}", source_system=255, source_component=190)
    assert m.wait_heartbeat(timeout=20) is not None, "no HEARTBEAT from the vehicle"
    return m


def _rate(n: int, seconds: float) -> str:
    return f"{n / seconds / 1e6:.2f} MB/s ({n} bytes in {seconds:.2f} s)"


def _list_logs(m, sysid: int, timeout: float = 10) -> dict[int, object]:
    m.mav.log_request_list_send(sysid, 1, 0, 0xFFFF)
    entries: dict[int, object] = {}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        e = m.recv_match(type="LOG_ENTRY", blocking=True, timeout=1)
        if e is None:
            continue
        entries[e.id] = e
        if e.num_logs == len(entries) or e.num_logs == 0:
            break
    return entries


def download_log(m, sysid: int, log_id: int, size: int, timeout: float = 120) -> tuple[bytes, int]:
    """The whole log, as QGroundControl fetches it: the rest of the log is requested, what a gap
    shows missing is requested again from the first missing byte. Returns (bytes, re-requests)."""
    buf = bytearray(size)
    have = bytearray((size + 89) // 90)
    rerequests = 0
    m.mav.log_request_data_send(sysid, 1, log_id, 0, ALL)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        d = m.recv_match(type="LOG_DATA", blocking=True, timeout=0.5)
        if d is not None and d.id == log_id and d.count:
            buf[d.ofs : d.ofs + d.count] = bytes(d.data[: d.count])
            have[d.ofs // 90] = 1
            if d.ofs + d.count < size:
                continue
        missing = have.find(0)
        if missing < 0:
            m.mav.log_request_end_send(sysid, 1)
            return bytes(buf), rerequests
        if d is None or d.ofs + d.count >= size:  # a silence, or the end reached with gaps behind
            rerequests += 1
            m.mav.log_request_data_send(sysid, 1, log_id, missing * 90, ALL)
    raise AssertionError(f"log {log_id}: {have.count(0)} chunks still missing after {timeout} s")


def test_log_list_and_download_with_pymavlink(vehicle):
    m = _gcs(vehicle)
    try:
        sysid = m.target_system
        entries = _list_logs(m, sysid)
        current = vehicle.tlog()
        assert sorted(entries) == [0, 1] and {e.num_logs for e in entries.values()} == {2}  # PX4's ids, from 0
        assert {e.last_log_num for e in entries.values()} == {1}
        assert entries[0].time_utc == OLD_START_US // 1_000_000 and entries[0].size == OLD_LOG_BYTES
        with open(current, "rb") as fh:
            start_us = struct.unpack(">Q", fh.read(8))[0]
        assert entries[1].time_utc == start_us // 1_000_000
        assert 0 < entries[1].size <= current.stat().st_size
        t0 = time.monotonic()
        data, rerequests = download_log(m, sysid, 0, OLD_LOG_BYTES)
        dt = time.monotonic() - t0
        assert data == vehicle.old_log.read_bytes()
        print(f"\nLOG_* download, pymavlink: {_rate(OLD_LOG_BYTES, dt)}, {rerequests} re-requests")
        data, _ = download_log(m, sysid, 1, entries[1].size)  # the log being written, as listed
        assert data == current.read_bytes()[: entries[1].size]
        m.mav.log_request_data_send(sysid, 1, 0, OLD_LOG_BYTES, 90)  # past the end: one LOG_DATA, count 0
        end = m.recv_match(type="LOG_DATA", blocking=True, timeout=5, condition=f"LOG_DATA.ofs == {OLD_LOG_BYTES}")
        assert end is not None and end.count == 0
    finally:
        m.close()


def _mavftp(m):
    from pymavlink.mavftp import MAVFTP

    return MAVFTP(m, target_system=m.target_system, target_component=1)


def test_mavftp_lists_and_gets_a_log_with_burst_read(vehicle, tmp_path):
    m = _gcs(vehicle)
    try:
        m.mav.command_long_send(
            m.target_system,
            1,
            mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE,
            0,
            mavutil.mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
            0,
            0,
            0,
            0,
            0,
            0,
        )
        av = m.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=10)
        assert av is not None and av.capabilities & mavutil.mavlink.MAV_PROTOCOL_CAPABILITY_FTP
        ftp = _mavftp(m)
        ret = ftp.cmd_list(["/"])
        assert ret.error_code == 0, ret
        assert sorted(e.name for e in ret.directory_listing if e.is_dir) == ["@PARAM", "fs", "logs", "state"]
        old, current = vehicle.old_log, vehicle.tlog()
        ret = ftp.cmd_list(["/logs"])
        assert ret.error_code == 0, ret
        listed = {e.name: e.size_b for e in ret.directory_listing if not e.is_dir}
        assert list(listed) == [old.name, current.name] and listed[old.name] == OLD_LOG_BYTES
        local = tmp_path / "got.tlog"
        t0 = time.monotonic()
        ftp.cmd_get([f"/logs/{old.name}", str(local)])
        ret = ftp.process_ftp_reply("OpenFileRO", timeout=120)
        dt = time.monotonic() - t0
        assert ret.error_code == 0, ret
        assert local.read_bytes() == old.read_bytes()
        print(f"\nFTP burst download, pymavlink mavftp: {_rate(OLD_LOG_BYTES, dt)}")
        ftp.cmd_get([f"/logs/{current.name}", str(local)])  # the log being written: as it was at the open
        ret = ftp.process_ftp_reply("OpenFileRO", timeout=60)
        assert ret.error_code == 0, ret
        got = local.read_bytes()
        assert len(got) >= listed[current.name] and got == current.read_bytes()[: len(got)]
        assert ftp.cmd_list(["/../"]).error_code != 0  # out of the tree: refused
    finally:
        m.close()


def test_mavftp_getparams_reads_param_pck(vehicle, tmp_path):
    m = _gcs(vehicle)
    try:
        ftp = _mavftp(m)
        out = tmp_path / "params.parm"
        ret = ftp.cmd_getparams([str(out)])
        ret = ftp.process_ftp_reply("getparams", timeout=30) if ret.error_code == 0 else ret
        assert ret.error_code == 0, ret
        lines = dict(
            line.split(",", 1) if "," in line else line.split(None, 1)
            for line in out.read_text().splitlines()
            if line.strip() and not line.startswith("#")
        )
        assert float(lines["MIS_TAKEOFF_ALT"]) == pytest.approx(2.5)
        assert int(float(lines["CAL_ACC0_ID"])) == 1310988
    finally:
        m.close()


# ------------------------------------------------------------------ MAVSDK 4
def test_mavsdk_log_files_and_ftp(vehicle, tmp_path):
    pytest.importorskip("mavsdk", minversion="4.0")
    from mavsdk.asyncio.plugins.ftp import FtpAsync
    from mavsdk.asyncio.plugins.log_files import LogFilesAsync

    from mavsdk_support import autopilot, sdk_log

    log = vehicle.old_log

    async def run() -> dict:
        out: dict = {}
        async with autopilot(vehicle.instance) as drone:
            logs = LogFilesAsync(drone)
            entries = await asyncio.wait_for(logs.get_entries(), 30)
            out["entries"] = [(e.id, e.size_bytes) for e in entries]
            target = tmp_path / "mavsdk_log.tlog"
            t0 = time.monotonic()
            async for _result, _progress in logs.download_log_file(entries[0], str(target)):
                pass  # ends with SUCCESS, raises on a failure
            out["log_s"] = time.monotonic() - t0
            out["log"] = target.read_bytes()

            ftp = FtpAsync(drone)
            listing = await asyncio.wait_for(ftp.list_directory("/logs"), 30)
            out["files"] = {e.name: e.size_bytes for e in listing.entries}
            t0 = time.monotonic()
            async for _result, _progress in ftp.download(f"/logs/{log.name}", str(tmp_path), True):
                pass
            out["ftp_s"] = time.monotonic() - t0
            out["identical"] = await asyncio.wait_for(
                ftp.are_files_identical(str(tmp_path / log.name), f"/logs/{log.name}"), 30
            )
        return out

    with sdk_log() as lines:
        try:
            out = asyncio.run(asyncio.wait_for(run(), 240))
        except Exception as exc:
            raise AssertionError(f"{exc!r}; MAVSDK said:\n" + "\n".join(lines)) from exc
    assert len(out["entries"]) == 2 and out["entries"][0] == (0, OLD_LOG_BYTES)
    assert out["log"] == log.read_bytes()
    print(f"\nLOG_* download, MAVSDK log_files: {_rate(OLD_LOG_BYTES, out['log_s'])}")
    assert (tmp_path / log.name).read_bytes() == log.read_bytes()
    print(f"FTP burst download, MAVSDK ftp: {_rate(OLD_LOG_BYTES, out['ftp_s'])}")
    assert out["files"][log.name] == OLD_LOG_BYTES and vehicle.tlog().name in out["files"]
    assert out["identical"] is True


# ------------------------------------------------------------------ MAVProxy
class MavProxy:
    """``mavproxy.py`` on the vehicle's GCS port, fed commands on stdin; its output collected."""

    def __init__(self, port: int, sysid: int, tmp: Path):
        import shutil
        import subprocess
        import threading

        exe = shutil.which("mavproxy.py")
        if exe is None:
            pytest.skip("mavproxy.py not installed (pip install MAVProxy==1.8.75)")
        self.proc = subprocess.Popen(
            [
                exe,
                f"--master=udpin:127.0.0.1:{port}",
                f"--target-system={sysid}",
                "--no-state",
                f"--state-basedir={tmp}",
                f"--logfile={tmp / 'mavproxy.tlog'}",
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            cwd=tmp,
            start_new_session=True,
        )
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())

    def send(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def wait_for(self, text: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        seen = 0
        while time.monotonic() < deadline:
            for line in self.lines[seen:]:
                if text in line:
                    return line
            seen = max(0, len(self.lines) - 1)
            time.sleep(0.1)
        raise AssertionError(f"MAVProxy never said {text!r}; it said:\n" + "\n".join(self.lines[-30:]))

    def stop(self) -> None:
        from trisitl.testing import stop_process_group

        stop_process_group(self.proc, 10)


def test_mavproxy_param_ftp_log_list_download_and_ftp_list(vehicle, tmp_path):
    mp = MavProxy(14550 + vehicle.instance, 1 + vehicle.instance, tmp_path)
    try:
        mp.wait_for("Detected vehicle", 30)
        # MAVProxy fetches the parameters as @PARAM/param.pck?withdefaults=1 when FTP answers
        from autopilot.system.params import ParamStore

        count = len(ParamStore(1.0))
        assert f"Received {count} parameters (ftp)" in mp.wait_for("parameters (ftp)", 60)
        mp.send("log list")
        line = mp.wait_for("Log 0 ", 30)
        assert f"size {OLD_LOG_BYTES}" in line and "numLogs 2" in line
        target = tmp_path / "mavproxy_log0.tlog"
        mp.send(f"log download 0 {target}")
        done = mp.wait_for("Finished downloading", 180)
        assert target.read_bytes() == vehicle.old_log.read_bytes()
        print(f"\nLOG_* download, MAVProxy: {done}")
        mp.send("ftp list /logs")
        mp.wait_for(vehicle.old_log.name, 30)
    finally:
        mp.stop()
