"""The flight log and a full disk (autopilot/logger/tlog.py): as PX4's logger, no log is started, and a log
stops, with less than 50 MiB free where it writes; a write that fails stops the log instead of raising
into the flight; what was written stays readable; the autopilot says it once ("[logger] Not logging; ...",
CRITICAL) and flies on. In-process: the free space is the test's, the node's links record what they send."""

from __future__ import annotations

import errno
from unittest import mock

from pymavlink import mavutil

from autopilot.logger import tlog as tlog_module
from autopilot.system.events import CRITICAL
from autopilot.mavlink import node as node_module
from autopilot.mavlink import node_sockets
from autopilot.logger.tlog import MIN_FREE_BYTES, TlogWriter
from fuzz_harness import RecordingLink
from trisitl_foundation.mavlink_io import mavlink

MIB = 1024 * 1024


def _frame(seq: int) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.seq = seq
    return mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(mav)


def _read(path) -> int:
    log = mavutil.mavlink_connection(str(path))
    n = 0
    while log.recv_match(type="HEARTBEAT") is not None:
        n += 1
    return n


def test_a_log_stops_below_50_mib_free_and_keeps_what_it_wrote(tmp_path):
    assert MIN_FREE_BYTES == 50 * MIB  # PX4's logger threshold
    free = [10_000 * MIB]
    w = TlogWriter(tmp_path / "f.tlog", free=lambda path: free[0])
    for i in range(10):
        w.write(_frame(i))
    w.flush()
    assert w.stopped is None
    free[0] = 49 * MIB
    for i in range(10, 15):
        w.write(_frame(i))
    w.flush()  # the look at the free space: below the threshold, the log stops (what was buffered is kept)
    assert w.stopped == "Not logging; storage almost full: 49 MiB"
    size = (tmp_path / "f.tlog").stat().st_size
    w.write(_frame(15))  # ignored from now on
    w.flush()
    w.close()
    assert (tmp_path / "f.tlog").stat().st_size == size
    assert _read(tmp_path / "f.tlog") == 15


def test_no_log_is_started_on_a_nearly_full_disk(tmp_path):
    w = TlogWriter(tmp_path / "g.tlog", free=lambda path: 3 * MIB)
    assert w.stopped == "Not logging; storage almost full: 3 MiB"
    w.write(_frame(0))
    w.flush()
    w.close()
    assert not (tmp_path / "g.tlog").exists()


def test_a_failed_write_stops_the_log_and_does_not_raise(tmp_path):
    w = TlogWriter(tmp_path / "h.tlog", free=lambda path: 10_000 * MIB)
    w.write(_frame(0))

    class Full:  # a file on a full disk: every call fails
        def write(self, *_):
            raise OSError(errno.ENOSPC, "No space left on device")

        flush = close = write

    w._fh.close()
    w._fh = Full()
    w.write(_frame(1))  # inside the lockstep step: must not raise
    assert w.stopped == "Not logging; write failed: No space left on device"
    w.write(_frame(2))
    w.flush()
    w.close()


def test_the_autopilot_says_it_once_and_flies_on(tmp_path, airframe, monkeypatch):
    free = [10_000 * MIB]
    monkeypatch.setattr(tlog_module, "free_bytes", lambda path: free[0])
    with mock.patch.object(node_sockets, "UdpLink", RecordingLink):
        node = node_module.AutopilotNode(
            airframe, 0, tmp_path / "state", {"TRI_ESTIMATOR": 0}, tmp_path / "logs" / "x.tlog", quiet=True
        )
    try:
        node.housekeeping(0.0)
        assert node.tlog.stopped is None
        free[0] = 20 * MIB
        node.housekeeping(1.0)
        node.housekeeping(2.0)  # said once, not every second
        node.drain_events()
        texts = [(m.severity, m.text) for m in node.gcs.outbox if m.get_type() == "STATUSTEXT"]
        said = [t for t in texts if "Not logging" in t[1]]
        assert said == [(CRITICAL, "[logger] Not logging; storage almost full: 20 MiB")], texts
        assert node.running
    finally:
        node.close()


def test_the_tlog_is_recorded_only_when_asked_and_trisitl_run_passes_it_on():
    """The ULog is the flight log; the .tlog is the option (``--tlog``, or ``--log-serve tlog``, which
    serves it), in the ``--log`` folder, never with ``--no-log``."""
    import argparse

    from trisitl import launcher

    def autopilot_args(argv):
        p = argparse.ArgumentParser()
        node_module.add_arguments(p)
        return p.parse_args(["--instance", "3", *argv])

    assert node_module.tlog_path(autopilot_args([])) is None
    path = node_module.tlog_path(autopilot_args(["--log", "here", "--tlog"]))
    assert path.parent.name == "here" and path.name.endswith("_instance3.tlog")
    assert node_module.tlog_path(autopilot_args(["--log-serve", "tlog"])) is not None
    assert node_module.tlog_path(autopilot_args(["--tlog", "--no-log"])) is None
    for argv, passed in (([], False), (["--tlog"], True), (["--tlog", "--no-log"], False)):
        _, auto = launcher.commands(launcher.build_args(argv))
        assert ("--tlog" in auto) is passed, (argv, auto)
