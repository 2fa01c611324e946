"""The ground-station links: GCS and API, polled and routed to one handler per message type.

- GCS: local ``18570 + instance``, sends to the shared ``14550`` (as every PX4 SITL instance; a fleet's
  ground station sees every vehicle there) and to the instance's own ``14550 + instance``
  (QGroundControl, MAVProxy);
- API: local ``14580 + instance``, sends to ``14540 + instance`` (MAVSDK);
- view: local ``19270 + instance``, no remote: it sends only to whoever talks to it, and of the streams
  only HEARTBEAT unless asked (SET_MESSAGE_INTERVAL): the 3-D viewer's link (docs/view.md), whose
  telemetry costs the GCS link's peers nothing.

Every link answers whoever talks to it. A handler gets the message and the
:class:`Peer` it came from, and answers through :meth:`GcsLinks.reply` /
:meth:`GcsLinks.say_to`; :meth:`GcsLinks.broadcast` goes to every link.
"""

from __future__ import annotations

import math
import time
from typing import Callable, NamedTuple

from trisitl_foundation.hil import AUTOPILOT_COMPONENT_ID
from trisitl_foundation.mavlink_io import Address, UdpLink

from autopilot.system.events import WARNING

GCS_POLL_PERIOD = 0.001  # s of wall time between polls of the GCS sockets


class Peer(NamedTuple):
    """Where a message came from: the link's name ("gcs", "api" or "view"), the link, the sender's address."""

    name: str
    link: UdpLink
    addr: Address


class GcsLinks:
    """``statustexts(severity, text)`` chunks a text into STATUSTEXT messages; ``say`` queues a
    text for every link; ``drain_events`` sends what is queued; ``log`` writes a line."""

    def __init__(
        self,
        gcs: UdpLink,
        api: UdpLink,
        system_id: int,
        statustexts,
        say,
        drain_events,
        log,
        view: UdpLink | None = None,
    ):
        self.gcs = gcs
        self.api = api
        self.view = view
        self.links = {"gcs": gcs, "api": api} if view is None else {"gcs": gcs, "api": api, "view": view}
        self.system_id = system_id
        self.statustexts = statustexts
        self.say = say
        self.drain_events = drain_events
        self.log = log
        self.handlers: dict[str, Callable] = {}
        self._last_poll = -math.inf

    # ---------------------------------------------------------------- routing
    def route(self, msg_type: str, handler: Callable, addressed: bool = True) -> None:
        """``handler(msg, peer)`` for ``msg_type``; ``addressed``: only for messages targeted at
        this vehicle (target_system/component 0 or ours), as the MAVLink routing rules say."""
        if addressed:

            def for_us(msg, peer, handler=handler):
                if self.for_us(msg):
                    handler(msg, peer)

            self.handlers[msg_type] = for_us
        else:
            self.handlers[msg_type] = handler

    def for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.system_id) and tc in (0, AUTOPILOT_COMPONENT_ID)

    def service(self, force: bool = False) -> None:
        """Read both links; ``force``: now (a wait said one is readable), else at most every
        GCS_POLL_PERIOD of wall time (in lockstep this runs every step: two empty recvfrom calls add up)."""
        now = time.monotonic()
        if not force and now - self._last_poll < GCS_POLL_PERIOD:
            return
        self._last_poll = now
        for name, link in self.links.items():
            for msg, addr in link.poll():
                handler = self.handlers.get(msg.get_type())
                if handler is None:
                    continue
                try:
                    handler(msg, Peer(name, link, addr))
                except Exception as exc:  # a bug must not take the vehicle down: report, keep flying
                    self.say(WARNING, f"error handling {msg.get_type()}: {exc}")
                    self.log(f"error handling {msg.get_type()} from {addr}: {exc!r}")
                self.drain_events()

    # ---------------------------------------------------------------- sending
    def reply(self, peer: Peer, msg) -> None:
        peer.link.send(msg, peer.addr)

    def say_to(self, peer: Peer, severity: int, text: str) -> None:
        for msg in self.statustexts(severity, text):
            self.reply(peer, msg)

    def broadcast(self, msg) -> None:
        if msg is None:
            return
        for link in self.links.values():
            link.send(msg)

    def sockets(self) -> list:
        return [link.sock for link in self.links.values()]

    def close(self) -> None:
        for link in self.links.values():
            link.close()
