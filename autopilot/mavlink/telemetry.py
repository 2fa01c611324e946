"""Telemetry: the builders of every outgoing message by name, and per-link streams.

The builders (:mod:`.status_messages`, :mod:`.state_messages`, :mod:`.sensor_streams`, the standard modes'
messages) read the flight controller's state and return a pymavlink message object; the shell packs it per
link. Stream intervals run on the plant's clock (simulated seconds), like everything in the autopilot.
"""

from __future__ import annotations

import heapq
import math
import zlib

from trisitl_foundation.mavlink_io import mavlink

from autopilot.flight_stack import FlightStack
from autopilot.mavlink import standard_modes
from autopilot.mavlink.sensor_streams import SensorStreams
from autopilot.mavlink.state_messages import StateMessages
from autopilot.mavlink.status_messages import StatusMessages

# Default stream rates (Hz of simulated time) per link kind, PX4-like "normal", "onboard" and "custom".
DEFAULT_RATES: dict[str, dict[str, float]] = {
    "gcs": {
        "HEARTBEAT": 1,
        "ESTIMATOR_STATUS": 1,
        "SYS_STATUS": 1,
        "EXTENDED_SYS_STATE": 1,
        "ATTITUDE": 20,
        "ATTITUDE_QUATERNION": 10,
        "LOCAL_POSITION_NED": 10,
        "GLOBAL_POSITION_INT": 10,
        "GPS_RAW_INT": 5,
        "HOME_POSITION": 0.5,
        "SERVO_OUTPUT_RAW": 5,
        "POSITION_TARGET_LOCAL_NED": 10,
        "ATTITUDE_TARGET": 2,
        "VFR_HUD": 4,
        "MISSION_CURRENT": 1,
        "ORBIT_EXECUTION_STATUS": 2,
        "BATTERY_STATUS": 0.5,
        "CURRENT_MODE": 0.5,
        "FENCE_STATUS": 1,
        "SCALED_PRESSURE": 1,
    },
    "api": {
        "HEARTBEAT": 1,
        "ESTIMATOR_STATUS": 1,
        "SYS_STATUS": 1,
        "EXTENDED_SYS_STATE": 2,
        "ATTITUDE": 20,
        "ATTITUDE_QUATERNION": 30,
        "LOCAL_POSITION_NED": 30,
        "GLOBAL_POSITION_INT": 30,
        "GPS_RAW_INT": 5,
        "HOME_POSITION": 0.5,
        "SERVO_OUTPUT_RAW": 5,
        "POSITION_TARGET_LOCAL_NED": 10,
        "ATTITUDE_TARGET": 10,
        "VFR_HUD": 4,
        "MISSION_CURRENT": 1,
        "ORBIT_EXECUTION_STATUS": 2,
        "BATTERY_STATUS": 0.5,
        "CURRENT_MODE": 0.5,
        "FENCE_STATUS": 1,
        "SCALED_PRESSURE": 1,
        "SYSTEM_TIME": 1,
    },
    # the view link (autopilot/mavlink/gcs_links.py): a link's HEARTBEAT, the rest on request, as PX4's custom mode
    "view": {"HEARTBEAT": 1},
}


class Telemetry:
    """Every message the vehicle builds, by name (``builders``) and by message id (``ids``), from its parts:
    ``status`` (:class:`StatusMessages`), ``state`` (:class:`StateMessages`), ``sensors`` (:class:`SensorStreams`)."""

    def __init__(self, stack: FlightStack, system_id: int):
        self.stack = stack
        self.fc = stack.commander
        self.status = StatusMessages(stack, system_id)
        self.state = StateMessages(stack)
        self.sensors = SensorStreams(stack)  # HIGHRES_IMU, ODOMETRY, SYSTEM_TIME, ground truth, ...
        self.builders = {**self.status.builders(), **self.state.builders(), **self.sensors.builders()}
        self.ids = {getattr(mavlink, f"MAVLINK_MSG_ID_{name}"): name for name in self.builders}
        # standard modes (autopilot/mavlink/standard_modes.py): messages of pymavlink's development dialect
        self.builders["CURRENT_MODE"] = lambda: standard_modes.current_mode(self.fc)
        self.builders["AVAILABLE_MODES_MONITOR"] = standard_modes.available_modes_monitor
        self.ids.update(
            {
                getattr(standard_modes.dialect, f"MAVLINK_MSG_ID_{name}"): name
                for name in ("CURRENT_MODE", "AVAILABLE_MODES_MONITOR")
            }
        )


def stream_phase(name: str, interval: float) -> float:
    """Where in its interval a stream's messages fall (s): a fixed fraction of it per message name (its CRC-32),
    HEARTBEAT at 0. Streams that all started at 0 would all be due at once on every common multiple of their
    intervals (at each whole second about twenty messages a link, several hundred microseconds of one step's
    work, while the plant waits); spread out, each step carries a few, inside the time the plant integrates.
    PX4's streams fall where their own timers put them, just as apart. The same for every link (a message due
    on both is built once) and every run (lockstep stays deterministic)."""
    if name == "HEARTBEAT":
        return 0.0
    return zlib.crc32(name.encode()) / 2**32 * interval


class Streams:
    """Message intervals of one link, on the plant clock."""

    def __init__(self, rates_hz: dict[str, float]):
        self.default = {name: 1.0 / hz for name, hz in rates_hz.items()}
        self.interval = dict(self.default)
        self.next_due = {name: stream_phase(name, iv) for name, iv in self.interval.items()}
        self._heap: list | None = None  # (next due, place in ``interval``, name): built at the next due()

    def set_interval(self, name: str, interval_us: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 stop, 0 default, else microseconds."""
        if interval_us < 0:
            self.interval.pop(name, None)
        elif interval_us == 0:
            if name in self.default:
                self.interval[name] = self.default[name]
            else:
                self.interval.pop(name, None)
        else:
            self.interval[name] = interval_us * 1e-6
        self.next_due[name] = 0.0
        self._heap = None

    def due(self, t: float) -> list[str]:
        """The streams due at ``t``, in the order of ``interval``; each one's next time set. A heap on the
        next times: a step looks at the streams due, not at all of them (about twenty a link, 250 steps
        a simulated second)."""
        heap = self._heap
        if heap is None:
            next_due = self.next_due
            heap = self._heap = [(next_due.get(name, 0.0), k, name) for k, name in enumerate(self.interval)]
            heapq.heapify(heap)
        if not heap or t + 1e-9 < heap[0][0]:
            return []
        taken = []
        interval, next_due = self.interval, self.next_due
        while heap and t + 1e-9 >= heap[0][0]:
            nd, k, name = heapq.heappop(heap)
            iv = interval[name]
            nd += iv
            if nd <= t:  # behind (a start, a gap): the next one after t, in the stream's own phase
                nd += (math.floor((t - nd) / iv) + 1) * iv
            next_due[name] = nd
            taken.append((k, name, nd))
        for k, name, nd in taken:
            heapq.heappush(heap, (nd, k, name))
        if len(taken) > 1:
            taken.sort()
        return [name for _, name, _ in taken]
