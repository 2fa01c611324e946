"""The viewer as a ground station of each vehicle: what the autopilot knows, over MAVLink.

One UDP socket per vehicle, talking to its GCS link (``18570 + instance``, docs/sitl.md) as QGroundControl
would: a HEARTBEAT every second (the link then counts us among its peers and streams its telemetry to us),
SET_MESSAGE_INTERVAL for DEBUG_VECT (e_x, e_R, chi: streamed to nobody unless asked), and the mission,
fence and rally lists downloaded (MISSION_REQUEST_LIST / MISSION_REQUEST_INT) at the start and again
every :data:`ITEMS_PERIOD_S`.

Why a ground-station client rather than a tap inside the autopilot: the autopilot stays as it is (nothing of
the viewer in its loop), the viewer sees exactly what any ground station sees, and a replay of a flight log
feeds the same :class:`trisitl.view.state.VehicleView` with the same messages.

Cheap on purpose: at ``--speed max`` the link streams a thousand datagrams a wall second or more, on a
machine whose cores the pair keeps busy. The socket is not watched by the event loop (a wake-up and a
callback per datagram cost the viewer several per cent of a core): :meth:`VehicleTap.tick`, 30 times a
wall second, drains what the kernel holds for it in one go; each datagram's message id is read from its
header and only the few messages the view uses are decoded.
"""

from __future__ import annotations

import socket
import time

from trisitl_foundation.hil import AUTOPILOT_COMPONENT_ID, ports_for
from trisitl_foundation.mavlink_io import mavlink

from trisitl.view.state import FENCE, MISSION, RALLY, VehicleView

HEARTBEAT_PERIOD_S = 1.0
ITEMS_PERIOD_S = 3.0  # wall seconds between downloads of the mission, fence and rally lists
DEBUG_VECT_INTERVAL_US = 50_000  # DEBUG_VECT every 50 ms of vehicle time: each of E_X, E_R, CHI at 6.7 Hz
VIEWER_SYSTEM_ID = 254  # not 255 (QGroundControl's), so that both may be connected
VIEWER_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER, a ground station
WANTED = frozenset(
    getattr(mavlink, f"MAVLINK_MSG_ID_{n}")
    for n in (
        "HEARTBEAT",
        "LOCAL_POSITION_NED",
        "POSITION_TARGET_LOCAL_NED",
        "HOME_POSITION",
        "DEBUG_VECT",
        "SYS_STATUS",
        "MISSION_CURRENT",
        "MISSION_COUNT",
        "MISSION_ITEM_INT",
        "MISSION_ACK",
        "COMMAND_ACK",
    )
)


def message_id(data: bytes) -> int:
    """The message id of a datagram's first frame (MAVLink 2 or 1), -1 when it is neither."""
    if len(data) >= 10 and data[0] == 0xFD:
        return data[7] | data[8] << 8 | data[9] << 16
    if len(data) >= 6 and data[0] == 0xFE:
        return data[5]
    return -1


class VehicleTap:
    """A ground-station link to one vehicle's GCS port, feeding ``view``: its own UDP socket on ``host``."""

    def __init__(self, view: VehicleView, instance: int, host: str = "127.0.0.1"):
        self.view = view
        self.target = view.sysid
        self.address = (host, ports_for(instance).gcs_local)
        self.mav = mavlink.MAVLink(None, VIEWER_SYSTEM_ID, VIEWER_COMPONENT_ID)
        self.mav.robust_parsing = True
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.bind((host, 0))
        self.received = 0
        self.decoded = 0
        self.skipped = 0
        self._download: dict | None = None  # {"type", "count", "items", "asked"} of the list being read
        self._queue = [MISSION, FENCE, RALLY]
        self._next_items = 0.0
        self._next_debug_ask = 0.0
        self._next_heartbeat = 0.0

    def _send(self, msg) -> None:
        try:
            self.sock.sendto(msg.pack(self.mav), self.address)
        except OSError:  # ECONNREFUSED from an earlier one (the vehicle is not up yet), a full buffer
            pass

    def drain(self, limit: int = 20000) -> int:
        """Every datagram the kernel holds for us (at most ``limit``): how many."""
        n = 0
        recv = self.sock.recv
        while n < limit:
            try:
                data = recv(65535)
            except BlockingIOError:
                break
            except OSError:  # ECONNREFUSED for a heartbeat sent before the vehicle was up: go on
                continue
            n += 1
            self.datagram_received(data)
        self.received += n
        return n

    def datagram_received(self, data: bytes, addr=None) -> None:
        if message_id(data) not in WANTED:
            self.skipped += 1
            return
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # a torn datagram: not ours to fix
            return
        for msg in msgs:
            if msg.get_srcSystem() != self.target or msg.get_srcComponent() != AUTOPILOT_COMPONENT_ID:
                continue
            self.decoded += 1
            t = msg.get_type()
            if t == "MISSION_COUNT":
                self._on_count(msg)
            elif t == "MISSION_ITEM_INT":
                self._on_item(msg)
            elif t == "MISSION_ACK":
                self._on_ack(msg)
            else:
                self.view.on_message(msg)

    # --------------------------------------------------------- the lists
    def _request_list(self, mission_type: int) -> None:
        self._download = {"type": mission_type, "count": None, "items": [], "asked": time.monotonic()}
        self._send(mavlink.MAVLink_mission_request_list_message(self.target, AUTOPILOT_COMPONENT_ID, mission_type))

    def _on_count(self, msg) -> None:
        d = self._download
        if d is None or msg.mission_type != d["type"]:
            return
        d["count"] = msg.count
        self._next_request()

    def _on_item(self, msg) -> None:
        d = self._download
        if d is None or msg.mission_type != d["type"] or msg.seq != len(d["items"]):
            return
        d["items"].append(msg)
        self._next_request()

    def _on_ack(self, msg) -> None:
        """A download refused (another ground station is uploading): that list again at the next round."""
        d = self._download
        if d is not None and msg.mission_type == d["type"] and msg.type != mavlink.MAV_MISSION_ACCEPTED:
            self._download = None

    def _next_request(self) -> None:
        d = self._download
        if d is None:
            return
        if len(d["items"]) < d["count"]:
            d["asked"] = time.monotonic()
            self._send(
                mavlink.MAVLink_mission_request_int_message(
                    self.target, AUTOPILOT_COMPONENT_ID, len(d["items"]), d["type"]
                )
            )
            return
        self._send(
            mavlink.MAVLink_mission_ack_message(
                self.target, AUTOPILOT_COMPONENT_ID, mavlink.MAV_MISSION_ACCEPTED, d["type"]
            )
        )
        self.view.set_items(d["type"], d["items"])
        self._download = None

    # --------------------------------------------------------- a few times a wall second
    def tick(self, now: float) -> None:
        """What came in since the last tick; HEARTBEAT every second; DEBUG_VECT asked for once the vehicle is
        heard; the lists' downloads."""
        self.drain()
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + HEARTBEAT_PERIOD_S
            self._send(
                mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3
                )
            )
        if not self.view.heard_mavlink:
            return
        if not self.view.debug and now >= self._next_debug_ask:
            self._next_debug_ask = now + 1.0  # asked again each second until DEBUG_VECT comes (a lost command)
            self._send(
                mavlink.MAVLink_command_long_message(
                    self.target,
                    AUTOPILOT_COMPONENT_ID,
                    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                    0,
                    mavlink.MAVLINK_MSG_ID_DEBUG_VECT,
                    DEBUG_VECT_INTERVAL_US,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            )
        d = self._download
        if d is not None and now - d["asked"] > 1.0:  # a lost request or answer: start that list again
            self._request_list(d["type"])
        elif d is None and now >= self._next_items:
            mission_type = self._queue.pop(0)
            self._queue.append(mission_type)
            if mission_type == RALLY:
                self._next_items = now + ITEMS_PERIOD_S
            self._request_list(mission_type)

    def close(self) -> None:
        self.sock.close()
