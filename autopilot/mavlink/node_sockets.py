"""The autopilot's four UDP endpoints (the plant, GCS, API and view links) and what of their traffic the
.tlog records (the shell: sockets and a file).

Ports come from the instance (``trisitl_foundation.hil.ports_for``, PX4 SITL's numbering); every endpoint
binds to ``bind`` (loopback unless told otherwise). The .tlog records the plant and GCS links both ways
(a SETUP_SIGNING's key left out) and only what arrives on the API and view links (their streams are a
client's own choice, not the vehicle's).
"""

from __future__ import annotations

from dataclasses import dataclass

from trisitl_foundation.hil import AUTOPILOT_COMPONENT_ID, LOOPBACK, InstancePorts
from trisitl_foundation.mavlink_io import UdpLink

from autopilot.logger.tlog import TlogWriter
from autopilot.mavlink.signing import carries_key


class TrafficRecorder:
    """The links' ``on_traffic`` hooks into a .tlog."""

    def __init__(self, tlog: TlogWriter):
        self.tlog = tlog

    def both_ways(self, raw: bytes, incoming: bool) -> None:
        self.tlog.write(raw)

    def both_ways_no_key(self, raw: bytes, incoming: bool) -> None:
        if not carries_key(raw):  # a SETUP_SIGNING: the key stays out of the log
            self.tlog.write(raw)

    def incoming_only(self, raw: bytes, incoming: bool) -> None:
        if incoming and not carries_key(raw):
            self.tlog.write(raw)


@dataclass
class NodeSockets:
    plant: UdpLink  # HIL_SENSOR in, HIL_ACTUATOR_CONTROLS out (its peer: the plant's port)
    gcs: UdpLink  # ground stations (QGroundControl's 14550 + N, and every --gcs-port)
    api: UdpLink  # MAVSDK and other API clients (14540 + N)
    view: UdpLink  # the 3-D viewer (docs/view.md): HEARTBEAT only unless asked


def open_sockets(
    ports: InstancePorts, system_id: int, bind: str, hil_port: int, tlog: TlogWriter | None
) -> NodeSockets:
    """The four endpoints bound, each with its .tlog hook when there is a .tlog."""
    rec = TrafficRecorder(tlog) if tlog is not None else None

    def link(local: tuple, remote: tuple | None, hook, **kw) -> UdpLink:
        return UdpLink(local, remote, system_id, AUTOPILOT_COMPONENT_ID, on_traffic=hook, **kw)

    gcs_remotes = tuple((LOOPBACK, port) for port in ports.gcs_remotes)
    return NodeSockets(
        plant=link(
            (bind, hil_port),
            (LOOPBACK if bind == "0.0.0.0" else bind, ports.plant),
            rec.both_ways if rec else None,
            remember_peers=False,
        ),
        gcs=link((bind, ports.gcs_local), gcs_remotes[0], rec.both_ways_no_key if rec else None, also=gcs_remotes[1:]),
        api=link((bind, ports.api_local), (LOOPBACK, ports.api_remote), rec.incoming_only if rec else None),
        view=link((bind, ports.view_local), None, rec.incoming_only if rec else None),
    )
