"""The vehicle's files on the ground-station links: the LOG_* protocol and MAVLink FTP over one folder.

One object for the node: it builds the folder (:mod:`.vehicle_files`), the
log protocol (:mod:`.log_protocol`) and the FTP server (:mod:`.ftp`), routes
their messages, and ``pump()`` streams what is in progress: at most one pump
per :data:`PUMP_PERIOD` of wall time, a bounded number of packets each, so a
download takes a bounded share of the node loop whatever the lockstep speed.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

from autopilot.mavlink.ftp import FtpProtocol, FtpServer
from autopilot.mavlink.log_protocol import LogProtocol
from autopilot.mavlink.param_pack import pack_store
from autopilot.mavlink.vehicle_files import VehicleFiles

PUMP_PERIOD = 0.001  # s of wall time between two pumps
LOG_DATA_PER_PUMP = 24  # LOG_DATA (90 bytes each) per pump
FTP_PER_PUMP = 12  # burst packets (up to 239 bytes each) per pump


class FileServices:
    def __init__(self, state_dir: Path, log_path: Path | None, instance: int, tlog, params, armed: Callable[[], bool],
                 links):
        self.files = VehicleFiles(state_dir, log_path, instance, tlog.flush if tlog is not None else None,
                                  lambda query: pack_store(params, query))
        self.logs = LogProtocol(self.files, links, armed, LOG_DATA_PER_PUMP)
        self.ftp = FtpProtocol(FtpServer(self.files, armed), links, FTP_PER_PUMP)
        self._next_pump = 0.0

    def register(self) -> None:
        self.logs.register()
        self.ftp.register()

    @property
    def busy(self) -> bool:
        return self.logs.busy or self.ftp.busy

    def pump(self) -> None:
        if not (self.logs.busy or self.ftp.busy):
            return
        now = time.monotonic()
        if now < self._next_pump:
            return
        self._next_pump = now + PUMP_PERIOD
        self.logs.pump()
        self.ftp.pump()
