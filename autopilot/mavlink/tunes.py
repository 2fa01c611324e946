"""PLAY_TUNE (QGroundControl's and MAVSDK's tune plugin): PX4 plays it on its buzzer; this vehicle
has none. The message has no answer (no COMMAND_ACK exists for it): it is taken, the tune kept as
the last one asked for (``last``, for a reader of the vehicle), and nothing else happens."""

from __future__ import annotations

from autopilot.mavlink.gcs_links import GcsLinks, Peer


class TuneInput:
    def __init__(self, links: GcsLinks):
        self.links = links
        self.last = ""

    def register(self) -> None:
        self.links.route("PLAY_TUNE", self.on_play_tune)

    def on_play_tune(self, msg, peer: Peer) -> None:
        self.last = (msg.tune + getattr(msg, "tune2", ""))[:230]
