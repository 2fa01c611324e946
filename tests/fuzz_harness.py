"""The autopilot node's MAVLink handling in-process, for fuzzing (tests/test_fuzz.py): no sockets.

:class:`FuzzedVehicle` builds the real :class:`autopilot.mavlink.node.AutopilotNode` (its handlers,
routing and telemetry exactly as over the wire) with socket-less links (:class:`RecordingLink`:
sends are packed by pymavlink and kept, never sent), and flies its flight stack on the pure plant
of a :class:`trisitl.headless.SimulatedVehicle` (ground truth). Datagrams go through the link's own
parser (``UdpLink.parse_datagram``, fast and robust paths) and each message to the handler the node
routed for it, without the node's catch-all: an exception is a failure here, not a STATUSTEXT.

It watches, on every plant step and after every message, what the issue asks:

- tilt (plant truth) below the envelope's limit (MPC_TILTMAX_AIR + a margin), no failure detector trip;
- never disarmed in the air (the fuzzer is built without PX4's force code in disarms);
- parameters unchanged: a PARAM_SET that might be valid (a known name, its float or its bytewise
  integer within the parameter's range) is withheld and counted, every other one must change nothing;
- missions (mission, fence, rally) changed only by a message the vehicle answered with MISSION_ACK
  ACCEPTED (a clear, a count of 0, a complete valid upload), and then to a valid list.
"""

from __future__ import annotations

import math
from pathlib import Path
from unittest import mock

from autopilot.missions.fence_rally import validate_fence, validate_rally
from autopilot.mavlink import node as node_module
from autopilot.mavlink import node_sockets
from autopilot.mavlink.commands import COMMANDS
from autopilot.mavlink.gcs_links import Peer
from autopilot.missions.mission import FRAME_LOCAL_NED, NAV_TAKEOFF, NAV_WAYPOINT, MissionItem, validate_mission
from flight_helpers import take_off
from trisitl_foundation.mavlink_io import UdpLink, mavlink
from trisitl.fuzz import FrameFuzzer, withheld
from trisitl.headless import SimulatedVehicle

TILT_MARGIN = 5.0  # deg over MPC_TILTMAX_AIR (tests/test_no_flip.py's)
PEERS = (("127.0.0.1", 14550), ("127.0.0.1", 14540), ("127.0.0.1", 40001))
MISSION = [
    (NAV_TAKEOFF, 0.0, 0.0, -5.0),
    (NAV_WAYPOINT, 8.0, 0.0, -6.0),
    (NAV_WAYPOINT, 8.0, 8.0, -6.0),
    (NAV_WAYPOINT, 0.0, 0.0, -5.0),
]


class _NoSocket:
    """What the log protocol's bulk sends call (``sock.sendto``): nothing goes out."""

    def sendto(self, buf, addr) -> int:
        return len(buf)


class RecordingLink(UdpLink):
    """A UdpLink with no socket: ``send`` packs with pymavlink (a message that cannot be packed raises, as it
    would on the wire) and keeps the message in ``sent`` (the last ``keep``); parsing is UdpLink's own."""

    def __init__(
        self,
        bind,
        remote=None,
        system_id: int = 1,
        component_id: int = 1,
        on_traffic=None,
        remember_peers: bool = True,
        also=(),
        **_,
    ):
        self.sock = _NoSocket()
        self._init_state(bind, remote, system_id, component_id, on_traffic, remember_peers, also)
        self.outbox: list = []

    def send(self, msg, addr=None) -> bytes:
        buf = msg.pack(self.mav)
        self.sent += 1
        self.outbox.append(msg)
        return buf

    def close(self) -> None:
        pass


def _mission() -> list[MissionItem]:
    return [
        MissionItem(i, FRAME_LOCAL_NED, cmd, int(i == 0), 1, 0.0, 0.5, 0.0, math.nan, x, y, z)
        for i, (cmd, x, y, z) in enumerate(MISSION)
    ]


class FuzzedVehicle:
    def __init__(self, airframe, state_dir: Path, seed: int = 0, **fuzz):
        with mock.patch.object(node_sockets, "UdpLink", RecordingLink):
            self.node = node_module.AutopilotNode(airframe, 0, state_dir, {"TRI_ESTIMATOR": 0}, None, quiet=True)
        node = self.node
        self.v = SimulatedVehicle(airframe, params=node.params)
        self.v.stack, self.v.commander, self.v.estimator = node.stack, node.fc, node.estimator
        self.fc = node.fc
        self.params = node.params
        self.stores = node.missions.stores  # mission type -> MissionStore
        self.stores[mavlink.MAV_MISSION_TYPE_MISSION].replace(_mission())
        self.fuzzer = FrameFuzzer(
            seed,
            node.sysid,
            1,
            focus=tuple(node.links.handlers),
            commands=tuple(COMMANDS),
            param_names=node.params.names(),
            force_disarm=False,
            **fuzz,
        )
        self.links = [("gcs", node.gcs), ("api", node.api)]
        self.ranges = {d.name: (d.minimum, d.maximum) for d in node.params.defs}
        self._expected_params = dict(node.params.values)
        self._expected_items = {t: s.items for t, s in self.stores.items()}
        # what happened
        self.delivered: dict[str, int] = {}
        self.withheld_param_sets = 0
        self.datagrams = 0
        self.mission_changes = 0
        self.peak_tilt = 0.0
        self.was_armed = node.fc.armed
        self.disarmed_in_air = []
        self.modes = set()
        self.takeoffs = 0

    # ------------------------------------------------------------ flying
    def take_off(self) -> None:
        take_off(self.v)  # the node's commander: the vehicle's is swapped for it

    def watch(self, v) -> None:
        w, x, y, z = v.plant.state.quaternion
        r22 = 1.0 - 2.0 * (x * x + y * y) / (w * w + x * x + y * y + z * z)
        self.peak_tilt = max(self.peak_tilt, math.degrees(math.acos(max(-1.0, min(1.0, r22)))))
        armed = self.fc.armed
        if self.was_armed and not armed and not v.plant.on_ground:
            self.disarmed_in_air.append(v.plant.time)
        if armed and not self.was_armed:
            self.takeoffs += 1
        self.was_armed = armed
        self.modes.add(self.fc.mode)

    def fly(self, seconds: float, per_step: int) -> None:
        """``seconds`` of flight, ``per_step`` fuzzed datagrams before each plant step (alternating links)."""
        node = self.node

        mission = self.stores[mavlink.MAV_MISSION_TYPE_MISSION]
        every = max(1, round(1.0 / self.v.plant.cfg.dt))  # steps in a second

        def each(v):
            self.watch(v)
            node._after_step(v.time)
            if not mission.items and v.step_index % every == 0:  # cleared (a valid input): a mission to fly again
                mission.replace(_mission())
                node.fc.plans.mission_replaced()
                self._expected_items[mavlink.MAV_MISSION_TYPE_MISSION] = mission.items
            for _ in range(per_step):
                self.deliver_datagram()

        self.v.run(seconds, each)
        self.watch(self.v)

    # --------------------------------------------------------- messages
    def deliver_datagram(self) -> None:
        name, link = self.links[self.datagrams % 2]
        self.datagrams += 1
        addr = PEERS[self.fuzzer.rng.integers(len(PEERS))]
        for msg in link.parse_datagram(self.fuzzer.datagram()):
            self.deliver(msg, Peer(name, link, addr))

    def deliver(self, msg, peer: Peer) -> None:
        """One decoded message to its handler (as GcsLinks.service routes it, without its catch-all), then
        the checks on what it may have changed."""
        kind = msg.get_type()
        handler = self.node.links.handlers.get(kind)
        if handler is None:
            return
        if kind in ("PARAM_SET", "SETUP_SIGNING") and withheld(self.ranges, self.node.sysid, msg):
            self.withheld_param_sets += 1
            return
        self.delivered[kind] = self.delivered.get(kind, 0) + 1
        outbox = peer.link.outbox
        outbox.clear()
        handler(msg, peer)
        self.node.drain_events()
        if self.params.values != self._expected_params:
            changed = {k: v for k, v in self.params.values.items() if self._expected_params.get(k) != v}
            raise AssertionError(f"{kind} changed parameters {changed}: {msg}")
        for t, store in self.stores.items():
            if store.items is not self._expected_items[t]:
                self._check_mission_change(t, store.items, msg, outbox)

    def _check_mission_change(self, mission_type: int, items, msg, outbox) -> None:
        acks = [
            m
            for m in outbox
            if m.get_type() == "MISSION_ACK"
            and m.mission_type in (mission_type, mavlink.MAV_MISSION_TYPE_ALL)
            and m.type == mavlink.MAV_MISSION_ACCEPTED
        ]
        assert acks, f"{msg.get_type()} changed mission type {mission_type} without MISSION_ACK ACCEPTED: {msg}"
        check = {
            mavlink.MAV_MISSION_TYPE_MISSION: validate_mission,
            mavlink.MAV_MISSION_TYPE_FENCE: validate_fence,
            mavlink.MAV_MISSION_TYPE_RALLY: validate_rally,
        }[mission_type]
        assert check(items) is None, f"{msg.get_type()} accepted an invalid list: {items}"
        self._expected_items[mission_type] = items
        self.mission_changes += 1

    # ---------------------------------------------------------- verdict
    def assert_safe(self) -> None:
        texts = self.v.texts()
        assert not any("Failure detector" in t for t in texts), self.summary()
        assert self.fc.failsafe != "attitude failure", self.summary()
        assert self.peak_tilt < self.params["MPC_TILTMAX_AIR"] + TILT_MARGIN, self.summary()
        assert not self.disarmed_in_air, f"disarmed in the air at t={self.disarmed_in_air}: {self.summary()}"
        assert self.params.values == self._expected_params

    def summary(self) -> str:
        return (
            f"{self.datagrams} datagrams, {sum(self.delivered.values())} messages handled, "
            f"{self.withheld_param_sets} possibly valid PARAM_SET or SETUP_SIGNING withheld, "
            f"{self.mission_changes} mission "
            f"changes, peak tilt {self.peak_tilt:.1f} deg, modes {sorted(m.name for m in self.modes)}, "
            f"arms {self.takeoffs}, last texts {self.v.texts()[-5:]}"
        )
