"""The viewer as a ground station of each vehicle: what the autopilot knows, over MAVLink.

One UDP socket per vehicle, talking to its view link (``19270 + instance``, docs/sitl.md): a MAVLink link of
the autopilot's like the GCS link, but one that streams only HEARTBEAT unless asked, and only to whoever
talks to it. The tap sends a HEARTBEAT every second (the link then counts it among its peers), asks with
SET_MESSAGE_INTERVAL for the few messages the view shows (:data:`STREAMS`), and downloads the mission,
fence and rally lists (MISSION_REQUEST_LIST / MISSION_REQUEST_INT) at the start and again every
:data:`ITEMS_PERIOD_S`.

Why a link of its own: on the GCS link the viewer would be one more peer of every message the link streams
(a ``sendto`` more for each, a thousand or more a wall second at ``--speed max``), and DEBUG_VECT, asked for
there, would go to every ground station of the link. On the view link the autopilot sends the viewer what it
asks for and nobody else anything.

Why a ground-station client rather than a tap inside the autopilot: the autopilot stays as it is (nothing of
the viewer in its loop), the viewer sees what any ground station sees, and a replay of a flight log feeds
the same :class:`trisitl.view.state.VehicleView` with the same messages.

The rates: a stream's interval is on the vehicle's clock (simulated time), the page's on the wall clock.
The tap asks for each of :data:`STREAMS` at its rate per *wall* second: the interval is the rate's period
times the vehicle's speed factor (simulated seconds per wall second, from the plant's truth, else from the
autopilot's own clock), asked again when the factor has moved by more than :data:`REASK_FACTOR` and every
:data:`REASK_S` (a lost command, a restarted autopilot). The autopilot so sends the viewer about sixty
messages a wall second, whatever the speed.

Cheap on purpose: the socket is not watched by the event loop (a wake-up and a callback per datagram):
:meth:`VehicleTap.tick`, at each of the viewer's wake-ups (30 a wall second with a page open, 10 without),
drains what the kernel holds for it in one go; each datagram's message id is read from its header and only
the messages the view uses are decoded.
"""

from __future__ import annotations

import socket
import time

from trisitl_foundation.hil import AUTOPILOT_COMPONENT_ID, ports_for
from trisitl_foundation.mavlink_io import mavlink

from trisitl.view.state import FENCE, MISSION, RALLY, VehicleView

HEARTBEAT_PERIOD_S = 1.0
ITEMS_PERIOD_S = 3.0  # wall seconds between downloads of the mission, fence and rally lists
# what the tap asks the view link for, in messages per wall second (the page draws 30 frames a wall second;
# HEARTBEAT, MISSION_CURRENT and HOME_POSITION also come at once on a change of mode, item or home)
STREAMS = {
    "HEARTBEAT": 2.0,  # mode, armed
    "LOCAL_POSITION_NED": 15.0,  # the estimate
    "POSITION_TARGET_LOCAL_NED": 10.0,  # the setpoint
    "DEBUG_VECT": 30.0,  # E_X, E_R and CHI in turn: each 10 a wall second
    "SYS_STATUS": 1.0,  # the battery as the autopilot knows it
    "MISSION_CURRENT": 2.0,
    "HOME_POSITION": 0.5,
}
MIN_INTERVAL_US = 4000  # a control step: no stream comes more often
REASK_FACTOR = 1.3  # the speed factor moved by more than this (either way): the intervals asked again
REASK_S = 5.0  # wall seconds between two askings at most
FACTOR_WINDOW_S = 1.0  # wall seconds over which the tap measures the autopilot's speed factor itself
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
    """A ground-station link to one vehicle's view link, feeding ``view``: its own UDP socket on ``host``."""

    def __init__(self, view: VehicleView, instance: int, host: str = "127.0.0.1"):
        self.view = view
        self.target = view.sysid
        self.address = (host, ports_for(instance).view_local)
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
        self._next_heartbeat = 0.0
        self._asked: tuple[float, float, bool] | None = None  # (wall time, speed factor, measured) of the last asking
        self._clock_marks: list[tuple[float, float]] = []  # (wall, autopilot time) of recent estimates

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

    # --------------------------------------------------------- the streams
    def speed_factor(self, now: float) -> float | None:
        """The vehicle's simulated seconds per wall second: the plant's truth says it, else the autopilot's
        clock (its estimates' time against the wall clock over :data:`FACTOR_WINDOW_S`); None before either."""
        factor = self.view.speed_factor()
        if factor is not None and factor > 0.0:
            return factor
        marks = self._clock_marks
        tb = self.view.time_boot
        if tb is not None and (not marks or tb != marks[-1][1]):
            if marks and tb < marks[-1][1]:  # the autopilot restarted: its clock from 0 again
                marks.clear()
            marks.append((now, tb))
            while len(marks) > 2 and now - marks[1][0] >= FACTOR_WINDOW_S:
                marks.pop(0)
        if len(marks) < 2 or marks[-1][0] - marks[0][0] < 0.2 * FACTOR_WINDOW_S or marks[-1][1] <= marks[0][1]:
            return None
        return (marks[-1][1] - marks[0][1]) / (marks[-1][0] - marks[0][0])

    def intervals(self, factor: float) -> dict[str, int]:
        """The interval (us of vehicle time) of each of :data:`STREAMS` at ``factor``."""
        return {name: max(MIN_INTERVAL_US, int(factor / hz * 1e6)) for name, hz in STREAMS.items()}

    def _ask_streams(self, now: float) -> None:
        """Each of :data:`STREAMS` asked for at its wall rate: at x1 while the factor is unknown, at once when it
        becomes known, when it has moved (at most once a second), and every REASK_S."""
        factor = self.speed_factor(now)
        asked = self._asked
        if asked is not None:
            if factor is None:
                if now - asked[0] < REASK_S:
                    return
            elif asked[2]:  # asked at a measured factor
                moved = not asked[1] / REASK_FACTOR <= factor <= asked[1] * REASK_FACTOR
                if now - asked[0] < (1.0 if moved else REASK_S):
                    return
        measured = factor is not None
        factor = factor if factor is not None else (asked[1] if asked is not None else 1.0)
        self._asked = (now, factor, measured)
        for name, interval in self.intervals(factor).items():
            self._send(
                mavlink.MAVLink_command_long_message(
                    self.target,
                    AUTOPILOT_COMPONENT_ID,
                    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                    0,
                    getattr(mavlink, f"MAVLINK_MSG_ID_{name}"),
                    interval,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            )

    # --------------------------------------------------------- a few times a wall second
    def tick(self, now: float) -> None:
        """What came in since the last tick; HEARTBEAT every second; the streams asked for once the vehicle is
        heard (and again as its speed factor moves); the lists' downloads."""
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
        self._ask_streams(now)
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
