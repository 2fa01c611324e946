"""A small ground-station client for any PX4-style vehicle, on pymavlink.

Used by the ``trisitl gcs`` scripts, ``trisitl check`` and the tests: the one
place for the waits (a heartbeat, the pre-arm health, a mode, the end of a
takeoff, the disarm). Every wait has a timeout, wall-clock seconds or a
:class:`Deadline` several steps share, and raises :class:`GcsError` with the
reason. PX4's mode numbers come from :mod:`trisitl_foundation.px4_modes`.
"""

from __future__ import annotations

import math
import os
import socket
import struct
import time
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
    # mavutil was imported before MAVLINK20 was set: switch it to MAVLink 2 (extension fields,
    # e.g. COMMAND_ACK.target_system, exist only there)
    os.environ["MAVLINK20"] = "1"
    mavutil.set_dialect(mavutil.current_dialect)
mavlink = mavutil.mavlink

from trisitl_foundation import px4_modes  # noqa: E402
from trisitl_foundation import signing  # noqa: E402

POSITION_YAW_MASK = 0b100111111000  # position + yaw (MAVSDK's set_position_ned)
LANDED_IN_AIR = 2  # MAV_LANDED_STATE_IN_AIR
REFUSAL_GRACE_S = 0.3  # wall s: a PARAM_VALUE without the value set waits this long for one with it
HEARTBEAT_PERIOD_S = 1.0  # wall seconds between our HEARTBEATs (QGroundControl, MAVProxy and MAVSDK send 1 Hz)
# bytes of socket receive buffer asked for (the kernel caps it at net.core.rmem_max): a vehicle at --speed max sends
# its telemetry on its own clock, a thousand messages a wall second and more; the default buffer (about 280
# datagrams) overflows as soon as this process is kept from the core for a quarter of a second, and a full buffer
# drops the newest datagrams: the COMMAND_ACK awaited among them
RECEIVE_BUFFER_BYTES = 4 * 1024 * 1024
px4_custom_mode = px4_modes.custom_mode  # HEARTBEAT.custom_mode of a mode name ("HOLD", "AUTO_MISSION", ...)
mode_name = px4_modes.name  # the PX4 name of a HEARTBEAT.custom_mode ("AUTO_LOITER", or "main M sub S")


class GcsError(RuntimeError):
    pass


class GcsTimeout(GcsError):
    """A wait ran out of time."""


class Deadline:
    """A wall-clock budget several waits share: ``left(what)`` is the time left, or GcsError once it is spent."""

    def __init__(self, seconds: float):
        self.seconds = seconds
        self.end = time.monotonic() + seconds

    def left(self, what: str = "") -> float:
        left = self.end - time.monotonic()
        if left <= 0:
            raise GcsTimeout(f"timed out after {self.seconds:g} s" + (f" waiting for {what}" if what else ""))
        return left


def _said(v: "Vehicle") -> str:
    return f" (vehicle says: {v.statustexts[-1]!r})" if v.statustexts else ""


def add_signing_argument(p) -> None:
    """``--signing-key FILE`` on a ``trisitl gcs`` command."""
    p.add_argument(
        "--signing-key",
        metavar="FILE",
        default=None,
        help="sign with the key in FILE (64 hex digits, or a passphrase as MAVProxy's 'signing key'): "
        "for a vehicle started with trisitl run --signing-key",
    )


def signing_key_of(args) -> bytes | None:
    """The key ``--signing-key`` names (None without it); GcsError when the file cannot be read."""
    path = getattr(args, "signing_key", None)
    if not path:
        return None
    try:
        return signing.read_key_file(path)
    except signing.SigningKeyError as exc:
        raise GcsError(str(exc)) from None


def _enlarge_receive_buffer(master) -> None:
    """RECEIVE_BUFFER_BYTES on a UDP connection's socket (mavutil's ``port``); other links as they are."""
    sock = getattr(master, "port", None)
    if isinstance(sock, socket.socket) and sock.type == socket.SOCK_DGRAM:
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        except OSError:  # not allowed here: the default buffer
            pass


class Vehicle:
    """One connection (default ``udpin:127.0.0.1:14550``, what QGroundControl listens on). ``signing_key``:
    MAVLink 2 signing (pymavlink's ``setup_signing``), every frame sent signed, frames received checked under
    the accept rules of :mod:`trisitl_foundation.signing` (``signing_counters`` counts the refused)."""

    def __init__(
        self,
        url: str = "udpin:127.0.0.1:14550",
        source_system: int = 255,
        source_component: int = 190,
        timeout: float = 30.0,
        signing_key: bytes | None = None,
    ):
        self.url = url
        self.master = mavutil.mavlink_connection(
            url, source_system=source_system, source_component=source_component, autoreconnect=True
        )
        _enlarge_receive_buffer(self.master)
        self.signing_counters = None
        if signing_key is not None:
            self.master.setup_signing(signing_key, sign_outgoing=True)
            self.signing_counters = signing.StreamGuard(self.master.mav).counters
        self.timeout = timeout
        self.target_system = 0
        self.target_component = 1
        self.last: dict[str, Any] = {}  # the last message of each type (pymavlink messages)
        self.statustexts: list[str] = []
        self._chunks: dict[int, str] = {}
        self._hello_at = -math.inf  # monotonic time of our last HEARTBEAT

    # ------------------------------------------------------------ receiving
    def _record(self, msg) -> None:
        t = msg.get_type()
        self.last[t] = msg
        if t == "STATUSTEXT":
            text = msg.text
            sid = getattr(msg, "id", 0)
            if not sid:
                self.statustexts.append(text)
                return
            # MAVLink 2 chunked text: same id, chunk_seq 0.., the last chunk is shorter than 50
            self._chunks[sid] = self._chunks.get(sid, "") + text
            if len(text) < 50:
                self.statustexts.append(self._chunks.pop(sid))

    def recv(self, types=None, timeout: float = 1.0, condition=None):
        """The next message of ``types`` (list or name) meeting ``condition``, or None after ``timeout``."""
        if isinstance(types, str):
            types = [types]
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            if self.target_system and time.monotonic() - self._hello_at >= HEARTBEAT_PERIOD_S:
                self.hello()  # 1 Hz, as every ground station: the vehicle keeps us as a peer and its data link alive
            msg = self.master.recv_match(blocking=True, timeout=min(left, 0.2))
            if msg is None:
                continue
            if msg.get_type() == "BAD_DATA":
                continue
            self._record(msg)
            if self.target_system and msg.get_srcSystem() != self.target_system:
                continue
            if types is None or msg.get_type() in types:
                if condition is None or condition(msg):
                    return msg

    def wait(self, types, condition=None, timeout: float | Deadline | None = None, what: str = "", watch=None):
        """The next message of ``types`` (list or name; None: any) meeting ``condition``; GcsError after
        ``timeout`` (seconds, default ``self.timeout``, or a shared :class:`Deadline`). ``watch(msg)`` sees
        every message from the vehicle while waiting and may raise to end the wait."""
        if watch is None and not isinstance(timeout, Deadline):
            msg = self.recv(types, timeout or self.timeout, condition)
            if msg is None:
                raise GcsTimeout(f"timed out waiting for {what or types}")
            return msg
        if isinstance(types, str):
            types = [types]
        deadline = timeout if isinstance(timeout, Deadline) else Deadline(timeout or self.timeout)
        while True:
            msg = self.recv(None, min(deadline.left(what or str(types)), 0.2))
            if msg is None:
                continue
            if watch is not None:
                watch(msg)
            if (types is None or msg.get_type() in types) and (condition is None or condition(msg)):
                return msg

    def hello(self) -> None:
        """One ground-station HEARTBEAT (a vehicle behind ``udpout`` learns our address from it)."""
        self._hello_at = time.monotonic()
        self.master.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def connect(self, timeout: float | Deadline | None = None, alive=None, hello: bool = False):
        """Until a vehicle's HEARTBEAT comes; it becomes the target. ``hello``: say hello every half second
        meanwhile; ``alive()`` False aborts (the vehicle's process died)."""
        deadline = timeout if isinstance(timeout, Deadline) else Deadline(timeout or self.timeout)
        while True:
            if alive is not None and not alive():
                raise GcsError("the vehicle's process exited")
            left = deadline.left("a vehicle heartbeat")
            if hello:
                self.hello()
            hb = self.recv(
                "HEARTBEAT",
                min(left, 0.5) if hello or alive is not None else left,
                lambda m: m.autopilot != mavlink.MAV_AUTOPILOT_INVALID,
            )
            if hb is not None:
                break
        self.target_system = hb.get_srcSystem()
        self.target_component = hb.get_srcComponent()
        self.master.target_system = self.target_system
        self.master.target_component = self.target_component
        return hb

    def pump(self, seconds: float) -> None:
        """Read (and remember) whatever arrives for ``seconds``."""
        self.recv(["__none__"], seconds)

    def drain(self) -> None:
        """Read (and remember) what has already arrived, without waiting: the next answer read is one to
        what is sent after this (a PX4-style vehicle announces every parameter change on every link, so
        an earlier change's PARAM_VALUE may still be waiting)."""
        while True:
            msg = self.master.recv_match(blocking=False)
            if msg is None:
                return
            if msg.get_type() != "BAD_DATA":
                self._record(msg)

    # ---------------------------------------------------------------- state
    @property
    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return bool(hb and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def in_air(self) -> bool:
        """The last EXTENDED_SYS_STATE said MAV_LANDED_STATE_IN_AIR."""
        ext = self.last.get("EXTENDED_SYS_STATE")
        return bool(ext is not None and ext.landed_state == LANDED_IN_AIR)

    def wait_healthy(self, timeout: float | Deadline | None = None, alive=None) -> None:
        """Until SYS_STATUS says the pre-arm checks pass and a HOME_POSITION has come (asked for with
        MAV_CMD_REQUEST_MESSAGE every 2 s until it does); ``alive()`` False aborts."""
        deadline = timeout if isinstance(timeout, Deadline) else Deadline(timeout or self.timeout)
        bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        asked = -math.inf
        while True:
            if alive is not None and not alive():
                raise GcsError("the vehicle's process exited")
            st = self.last.get("SYS_STATUS")
            prearm = bool(st is not None and st.onboard_control_sensors_health & bit)
            if prearm and "HOME_POSITION" in self.last:
                return
            try:
                left = deadline.left("the pre-arm checks to pass (SYS_STATUS)" if not prearm else "HOME_POSITION")
            except GcsTimeout as exc:
                raise GcsTimeout(f"{exc}{_said(self)}") from None
            if "HOME_POSITION" not in self.last and time.monotonic() - asked > 2.0:
                asked = time.monotonic()
                self.master.mav.command_long_send(
                    self.target_system,
                    self.target_component,
                    mavlink.MAV_CMD_REQUEST_MESSAGE,
                    0,
                    mavlink.MAVLINK_MSG_ID_HOME_POSITION,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            self.recv(["SYS_STATUS", "HOME_POSITION"], min(left, 0.5))

    def position(self, timeout: float = 5.0):
        m = self.wait("LOCAL_POSITION_NED", timeout=timeout)
        return m.x, m.y, m.z

    # ------------------------------------------------------------- commands
    def command(self, command: int, *params: float, check: bool = True, timeout: float = 5.0, retries: int = 3):
        """COMMAND_LONG with retries; returns the COMMAND_ACK (raises on a refusal when ``check``)."""
        p = list(params) + [0.0] * (7 - len(params))
        for _ in range(retries):
            self.master.mav.command_long_send(self.target_system, self.target_component, command, 0, *p)
            ack = self.recv("COMMAND_ACK", timeout, lambda m: m.command == command)
            if ack is not None:
                if check and ack.result != mavlink.MAV_RESULT_ACCEPTED:
                    reason = self.statustexts[-1] if self.statustexts else ""
                    raise GcsError(f"command {command} refused (result {ack.result}) {reason}")
                return ack
        raise GcsError(f"no COMMAND_ACK for command {command}")

    def arm(self, force: bool = False):
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196 if force else 0)

    def disarm(self, force: bool = False):
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)

    def set_mode(self, name: str):
        main, sub = px4_modes.decode(px4_custom_mode(name))
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def takeoff(self, altitude_amsl: float = math.nan):
        return self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, altitude_amsl)

    def land(self):
        return self.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)

    def send_land(self) -> bool:
        """One NAV_LAND, no waiting for the ACK (after a failure in flight); False if it could not be sent."""
        try:
            self.master.mav.command_long_send(
                self.target_system,
                self.target_component,
                mavlink.MAV_CMD_NAV_LAND,
                0,
                0,
                0,
                0,
                math.nan,
                math.nan,
                math.nan,
                math.nan,
            )
        except OSError:
            return False
        return True

    def wait_mode(self, name: str, timeout: float | Deadline | None = None, watch=None):
        cm = px4_custom_mode(name)
        return self.wait("HEARTBEAT", lambda m: m.custom_mode == cm, timeout, f"mode {name}", watch)

    def wait_landed_state(self, state: int, timeout: float | Deadline | None = None):
        return self.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == state, timeout, f"landed state {state}")

    def wait_disarmed(self, timeout: float | Deadline | None = None, what: str = "disarm", watch=None):
        return self.wait(
            "HEARTBEAT", lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, timeout, what, watch
        )

    def wait_takeoff(
        self, timeout: float | Deadline | None = None, altitude: float | None = None, tolerance: float = 0.3, watch=None
    ):
        """Until the takeoff has finished: in the air (EXTENDED_SYS_STATE) and in Hold (HEARTBEAT), both seen
        during the wait, and with ``altitude`` within ``tolerance`` m of that height above home
        (LOCAL_POSITION_NED against HOME_POSITION). GcsError when the vehicle disarms meanwhile or the time
        is up (with its last STATUSTEXT). Returns the last LOCAL_POSITION_NED (None if none came)."""
        hold = px4_custom_mode("HOLD")
        seen = {}

        def note(m):
            t = m.get_type()
            if t == "HEARTBEAT" and not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
                raise GcsError("the vehicle disarmed during the takeoff" + _said(self))
            seen[t] = m
            if watch is not None:
                watch(m)

        def done(_m) -> bool:
            hb, ext = seen.get("HEARTBEAT"), seen.get("EXTENDED_SYS_STATE")
            if hb is None or hb.custom_mode != hold or ext is None or ext.landed_state != LANDED_IN_AIR:
                return False
            if altitude is None:
                return True
            pos, home = seen.get("LOCAL_POSITION_NED"), self.last.get("HOME_POSITION")
            return pos is not None and abs(-(pos.z - (home.z if home is not None else 0.0)) - altitude) < tolerance

        what = "the takeoff to finish (in air and in Hold" + (f", at {altitude:g} m)" if altitude is not None else ")")
        try:
            self.wait(["HEARTBEAT", "EXTENDED_SYS_STATE", "LOCAL_POSITION_NED"], done, timeout, what, note)
        except GcsTimeout as exc:
            raise GcsTimeout(f"{exc}{_said(self)}") from None
        return self.last.get("LOCAL_POSITION_NED")

    # ------------------------------------------------------------ offboard
    def send_position_ned(
        self, x: float, y: float, z: float, yaw: float = 0.0, frame: int = mavlink.MAV_FRAME_LOCAL_NED
    ) -> None:
        self.master.mav.set_position_target_local_ned_send(
            0, self.target_system, self.target_component, frame, POSITION_YAW_MASK, x, y, z, 0, 0, 0, 0, 0, 0, yaw, 0
        )

    # ------------------------------------------------------------ parameters
    def param_list(self, timeout: float = 10.0) -> dict[str, object]:
        self.master.mav.param_request_list_send(self.target_system, self.target_component)
        params: dict[str, object] = {}
        count = None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.recv("PARAM_VALUE", 1.0)
            if m is None or m.param_index == 65535:  # PX4's _HASH_CHECK (index -1) is no parameter
                continue
            params[m.param_id] = m
            count = m.param_count
            if len(params) >= count:
                return params
        raise GcsError(f"parameter list incomplete: {len(params)} of {count}")

    def param_value(self, name: str, timeout: float = 3.0, tries: int = 3):
        """The vehicle's PARAM_VALUE for ``name`` (asked up to ``tries`` times), or None."""
        self.drain()
        for _ in range(tries):
            self.master.mav.param_request_read_send(self.target_system, self.target_component, name.encode(), -1)
            m = self.recv("PARAM_VALUE", timeout, lambda m: m.param_id == name)
            if m is not None:
                return m
        return None

    def param_get(self, name: str, timeout: float = 3.0) -> float:
        m = self.param_value(name, timeout)
        if m is None:
            raise GcsError(f"no PARAM_VALUE for {name}")
        return decode_param(m)

    def param_set(
        self, name: str, value: float, param_type: int = mavlink.MAV_PARAM_TYPE_REAL32, timeout: float = 3.0
    ) -> float:
        """Send PARAM_SET; returns the value the vehicle reports back (the old one if refused).

        The PARAM_VALUE that carries the value sent is the answer. One with another value may be a
        refusal (the old value) or an earlier change still being announced (a PX4-style vehicle
        announces every change on every link, the sender's too): it is taken as the answer only when
        no PARAM_VALUE with the value sent follows within REFUSAL_GRACE_S."""
        wire = value
        if param_type == mavlink.MAV_PARAM_TYPE_INT32:
            wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        sent = struct.pack("<f", wire)
        self.drain()
        for _ in range(3):
            self.master.mav.param_set_send(self.target_system, self.target_component, name.encode(), wire, param_type)
            m = self.recv("PARAM_VALUE", timeout, lambda m: m.param_id == name)
            if m is None:
                continue
            if struct.pack("<f", m.param_value) != sent:
                same = self.recv(
                    "PARAM_VALUE",
                    REFUSAL_GRACE_S,
                    lambda x: x.param_id == name and struct.pack("<f", x.param_value) == sent,
                )
                m = same if same is not None else m
            return decode_param(m)
        raise GcsError(f"no PARAM_VALUE after setting {name}")

    def close(self) -> None:
        self.master.close()


def decode_param(m) -> float:
    """A PARAM_VALUE's value, undoing PX4's bytewise encoding of integers."""
    if m.param_type in (mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_UINT32):
        return float(struct.unpack("<i", struct.pack("<f", m.param_value))[0])
    return float(m.param_value)
