"""MAVLink 2 signing of the ground-station links (GCS and API; the plant's HIL link stays unsigned).

The key and the last timestamp live in ``STATE_DIR/signing.json`` (written atomically, as parameters and
missions: a ``kill -9`` leaves the old or the new file). Once a key is set every frame sent on those links
is signed and every frame received is checked by pymavlink under the accept rules of
:mod:`trisitl_foundation.signing` (replays and forgeries refused without moving the sender's stream,
unsigned frames refused but for PX4's short allowlist).

Timestamps follow the wall clock (10 us since 2015; the MAVLink signing guide): every
HOUSEKEEPING period ours is raised to the clock (an idle link must not fall behind: a peer refuses a new
stream more than a minute behind its own) and saved once it has moved SAVE_EVERY since the last save, or at
once while it runs ahead of the clock (a peer's newer timestamp raised it, or a restart with the clock
behind the saved value). At start it is restored to the later of the clock and the saved value plus
RESTORE_AHEAD: while ours follows the clock, the clock alone is past every timestamp used before a crash;
while it is ahead, the last save is at most one period and its messages behind. A fixed lead added at every
start would pile up over quick crash-restarts until ground stations refused the vehicle as a stale stream.

SETUP_SIGNING (the key in, as MAVProxy's ``signing setup``) is honoured only while disarmed; once a key is
set only a frame signed with it gets through the link, so neither an unsigned message nor a wrong key can
change or remove it. The first key may come unsigned, as in PX4 (a vehicle with no key accepts
everything); ``--signing-key FILE`` sets it at start instead, like PX4's key over USB. An all-zero key with
a zero timestamp turns signing off. The message carries the key in clear: it is kept out of the flight log.
"""

from __future__ import annotations

import json
from pathlib import Path

from trisitl_foundation import signing
from trisitl_foundation.mavlink_io import mavlink

from autopilot.system.events import NOTICE, WARNING
from autopilot.system.storage import write_json_atomic

SAVE_EVERY = 10 * signing.TICKS_PER_S  # saved when ours has moved this far since the last save
RESTORE_AHEAD = (
    signing.TICKS_PER_S
)  # at start: the saved value plus this (one housekeeping period), if the clock is behind
REPORT_PERIOD = 5.0  # s of wall time between two reports of refused frames
SIGNING_FILE = "signing.json"


class SigningStore:
    """``signing.json``: ``{"key": 64 hex digits or null, "timestamp": int}``."""

    def __init__(self, path: Path):
        self.path = Path(path)

    def load(self) -> tuple[bytes | None, int]:
        """(key or None, saved timestamp); SigningKeyError when the file is there but unreadable (a vehicle
        whose key cannot be read refuses to start rather than fly unsigned)."""
        if not self.path.exists():
            return None, 0
        try:
            data = json.loads(self.path.read_text())
            key = data["key"]
            ts = int(data["timestamp"])
            key = bytes.fromhex(key) if key is not None else None
            if key is not None and len(key) != signing.KEY_LEN or ts < 0:
                raise ValueError("bad key length or timestamp")
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise signing.SigningKeyError(f"{self.path}: unreadable signing key ({exc}); fix or remove it") from None
        return key, ts

    def save(self, key: bytes | None, timestamp: int) -> None:
        write_json_atomic(self.path, {"key": key.hex() if key is not None else None, "timestamp": int(timestamp)})


class SigningControl:
    """The key of the ground-station links, SETUP_SIGNING, the timestamp's upkeep, the refusal reports.

    ``links``: the :class:`GcsLinks`; ``armed()``; ``say(severity, text)`` a STATUSTEXT for everyone;
    ``clock()`` the Unix time (wall clock); ``start_key``: ``--signing-key``'s key, stored if new."""

    def __init__(self, state_dir: Path, links, armed, say, log, start_key: bytes | None = None, clock=None):
        import time

        self.store = SigningStore(Path(state_dir) / SIGNING_FILE)
        self.links = links
        self.armed = armed
        self.say = say
        self.log = log
        self.clock = clock or time.time
        key, saved = self.store.load()
        self.saved = saved
        self.key: bytes | None = None
        ts = max(self._now(), saved + RESTORE_AHEAD if saved else 0)
        if start_key is not None and start_key != key:
            key, ts = start_key, self._now()  # a new key: its own timestamps, from the clock
            self.store.save(key, ts)
            self.saved = ts
        elif key is not None and ts > self._now():  # the clock is behind: what we start from, kept at once
            self.store.save(key, ts)
            self.saved = ts
        if key is not None:
            self._apply(key, ts)
        self._reported = 0
        self._next_report = 0.0

    def _now(self) -> int:
        return signing.timestamp_at(self.clock())

    @property
    def active(self) -> bool:
        return self.key is not None

    def timestamp(self) -> int:
        return max((link.mav.signing.timestamp for link in self.links.links.values()), default=0)

    def counters(self) -> signing.SigningCounters:
        total = signing.SigningCounters()
        for link in self.links.links.values():
            if link.signing_guard is not None:
                c = link.signing_guard.counters
                for f in vars(total):
                    setattr(total, f, getattr(total, f) + getattr(c, f))
        return total

    def _apply(self, key: bytes | None, ts: int) -> None:
        self.key = key
        for link_id, link in enumerate(self.links.links.values()):
            link.sign(key, ts, link_id)

    # ------------------------------------------------------------ SETUP_SIGNING
    def register(self) -> None:
        self.links.route("SETUP_SIGNING", self.on_setup_signing)

    def on_setup_signing(self, msg, peer) -> None:
        refusal = self.refusal(msg)
        if refusal:
            self.links.say_to(peer, WARNING, f"Signing: {refusal}")
            self.log(f"SETUP_SIGNING from {peer.addr} refused: {refusal}")
            return
        key = bytes(msg.secret_key)
        if signing.is_disable_request(key, msg.initial_timestamp):
            ts = self.timestamp()
            self.store.save(None, ts)
            self.saved = ts
            self._apply(None, 0)
            self.say(NOTICE, "Signing: off")
            self.log(f"signing turned off by {peer.addr}")
            return
        ts = max(msg.initial_timestamp, self._now(), self.timestamp() if key == self.key else 0)
        self.store.save(key, ts)
        self.saved = ts
        self._apply(key, ts)
        self.say(NOTICE, "Signing: key set")
        self.log(f"signing key set by {peer.addr}")

    def refusal(self, msg) -> str:
        """Why a SETUP_SIGNING is refused ("" if it is not)."""
        if self.armed():
            return "key change refused while armed"
        if self.active and not signing.was_signed(msg):
            return "key change needs a signed message"  # the link refuses it first; kept for any other path
        if len(msg.secret_key) != signing.KEY_LEN:
            return "bad key length"
        return ""

    # ------------------------------------------------------------ upkeep
    def tick(self, monotonic_now: float) -> None:
        """Every HOUSEKEEPING period (wall time): timestamps up to the clock, saved when due, refusals said."""
        if self.key is None:
            return
        now = self._now()
        for link in self.links.links.values():
            s = link.mav.signing
            if s.timestamp < now:
                s.timestamp = now
        ts = self.timestamp()
        if ts - self.saved >= SAVE_EVERY or (ts > now and ts > self.saved):
            self.store.save(self.key, ts)
            self.saved = ts
        if monotonic_now >= self._next_report:
            c = self.counters()
            refused = c.refused()
            if refused != self._reported:
                self._reported = refused
                self._next_report = monotonic_now + REPORT_PERIOD
                self.say(
                    WARNING,
                    f"Signing: refused {c.replayed} replayed, {c.forged} forged, "
                    f"{c.stale} stale, {c.unsigned} unsigned",
                )
                self.log(f"signing: {c.summary()}")

    def close(self) -> None:
        """At a clean stop: the timestamp reached, saved (a failure to is only logged: the links still close)."""
        if self.key is not None and self.timestamp() > self.saved:
            try:
                self.store.save(self.key, self.timestamp())
                self.saved = self.timestamp()
            except OSError as exc:
                self.log(f"signing: timestamp not saved: {exc}")


def carries_key(raw: bytes) -> bool:
    """A MAVLink 2 SETUP_SIGNING frame (the key in clear): not for the flight log."""
    return (
        len(raw) > 9
        and raw[0] == 0xFD
        and (raw[7] | raw[8] << 8 | raw[9] << 16) == mavlink.MAVLINK_MSG_ID_SETUP_SIGNING
    )
