"""MANUAL_CONTROL off the wire (a ground station's joystick, MAVSDK's manual_control plugin) into
the commander's manual input, in PX4's scaling (autopilot/system/manual_input.py). Refusals reach the
sender at most once a second."""

from __future__ import annotations

from autopilot.system.events import WARNING
from autopilot.mavlink.gcs_links import GcsLinks, Peer
from autopilot.mavlink.offboard_input import REFUSAL_NOTICE_PERIOD, NoticeLimiter


class ManualControlInput:
    def __init__(self, stack, links: GcsLinks):
        self.fc = stack.commander
        self.links = links
        self.refusals = NoticeLimiter(REFUSAL_NOTICE_PERIOD)

    def register(self) -> None:
        self.links.route("MANUAL_CONTROL", self.on_manual_control)

    def on_manual_control(self, msg, peer: Peer) -> None:
        if msg.target not in (0, self.links.system_id):  # MANUAL_CONTROL names its vehicle in ``target``
            return
        r = self.fc.nav_commands.manual_control(msg.x, msg.y, msg.z, msg.r)
        if not r.ok and self.refusals.allow(self.fc.time):
            self.links.say_to(peer, WARNING, r.reason)
