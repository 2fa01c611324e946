"""MAVLink 2 message signing on a pymavlink ``MAVLink`` object: keys, timestamps, the accept rules.

pymavlink signs and checks (``MAVLink_message.sign_packet``, ``MAVLink.check_signature``: SHA-256 of the
key and the frame, 48 bits kept); this module only sets it up and puts one rule of the MAVLink signing
guide back in order: pymavlink records a stream's new timestamp *before* it compares the signature, so one
forged frame with a timestamp far ahead would lock the legitimate sender out of its own stream until its
clock caught up. :class:`StreamGuard` undoes the record when the signature fails (a stream's timestamp
moves only on a frame that checks out) and counts why each frame was refused.

The accept rules (mavlink.io, guide/message_signing): a signed frame is accepted when its signature checks
out and its timestamp is newer than the last accepted one of its stream, the (link id, system id,
component id) it came from; a stream not seen before is accepted unless its timestamp is more than a
minute behind ours. An unsigned frame (or one whose signature fails) is accepted only when its message id
is on the allowlist: PX4's (``mavlink_sign_control.cpp``: RADIO_STATUS, ADSB_VEHICLE, COLLISION; a radio
modem or a traffic receiver cannot sign). HEARTBEAT is not on it: an unsigned heartbeat would keep the
ground-station-lost failsafe from firing for a ground station that can command nothing.

Timestamps count 10 microseconds since 2015-01-01 00:00:00 UTC.
"""

from __future__ import annotations

import hashlib
import os
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

EPOCH_2015 = 1420070400  # s: 2015-01-01 00:00:00 UTC in Unix time
TICKS_PER_S = 100_000  # timestamp units (10 us) per second
NEW_STREAM_WINDOW = 60 * TICKS_PER_S  # a new stream may be this far behind our timestamp (pymavlink: 6000 * 1000)
KEY_LEN = 32

# accepted unsigned once a key is set: PX4's list (mavlink_sign_control.cpp)
ALLOW_UNSIGNED = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_RADIO_STATUS,
        mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE,
        mavlink.MAVLINK_MSG_ID_COLLISION,
    }
)


class SigningKeyError(ValueError):
    pass


def timestamp_at(unix_s: float) -> int:
    """The signing timestamp of Unix time ``unix_s`` (0 before 2015)."""
    return max(0, int((unix_s - EPOCH_2015) * TICKS_PER_S))


def now_timestamp() -> int:
    return timestamp_at(time.time())


def passphrase_key(passphrase: str) -> bytes:
    """MAVProxy's ``signing setup PASSPHRASE`` / ``signing key PASSPHRASE``: the SHA-256 of the passphrase."""
    return hashlib.sha256(passphrase.encode("ascii")).digest()


def parse_key(text: str) -> bytes:
    """A key file's content: 64 hex digits are the 32-byte key itself, anything else on the first line a
    passphrase, hashed as MAVProxy does (so ``signing key PASSPHRASE`` there pairs with the file)."""
    line = text.strip().splitlines()[0].strip() if text.strip() else ""
    if not line:
        raise SigningKeyError("empty signing key")
    if len(line) == 2 * KEY_LEN:
        try:
            return bytes.fromhex(line)
        except ValueError:
            pass
    try:
        return passphrase_key(line)
    except UnicodeEncodeError:
        raise SigningKeyError("a signing passphrase must be ASCII (MAVProxy hashes it as such)") from None


def read_key_file(path) -> bytes:
    try:
        return parse_key(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise SigningKeyError(f"signing key {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise SigningKeyError(f"signing key {path}: not text (64 hex digits or a passphrase)") from None
    except SigningKeyError as exc:
        raise SigningKeyError(f"signing key {path}: {exc}") from None


def frame_timestamp(msgbuf) -> int:
    """The timestamp of a signed MAVLink 2 frame (its signature's bytes 1..6, little-endian)."""
    return int.from_bytes(bytes(msgbuf[-12:-6]), "little")


@dataclass
class SigningCounters:
    """Frames refused by reason, and accepted unsigned (allowlisted)."""

    replayed: int = 0  # timestamp not newer than the stream's last accepted one
    stale: int = 0  # a new stream more than NEW_STREAM_WINDOW behind our timestamp
    forged: int = 0  # the signature does not check out (wrong key, altered frame)
    unsigned: int = 0  # unsigned and not on the allowlist
    allowed_unsigned: int = 0  # unsigned (or badly signed) but on the allowlist

    def refused(self) -> int:
        return self.replayed + self.stale + self.forged + self.unsigned

    def summary(self) -> str:
        return (
            f"{self.replayed} replayed, {self.forged} forged, {self.stale} stale, {self.unsigned} unsigned "
            f"refused; {self.allowed_unsigned} unsigned allowed"
        )


class StreamGuard:
    """pymavlink's signature check and unsigned-message callback on one ``MAVLink`` object, with the
    stream timestamp recorded only once a signature checks out, and the reasons counted."""

    def __init__(self, mav, allow: frozenset[int] = ALLOW_UNSIGNED, counters: SigningCounters | None = None):
        self.mav = mav
        self.allow = allow
        self.counters = counters if counters is not None else SigningCounters()
        self._check = type(mav).check_signature.__get__(mav)  # pymavlink's own
        self._bad_signed = False  # the frame being decoded was signed and refused (already counted)
        mav.check_signature = self.check_signature
        mav.signing.allow_unsigned_callback = self.allow_unsigned

    def check_signature(self, msgbuf, src_system: int, src_component: int) -> bool:
        signing = self.mav.signing
        stream = (msgbuf[-13], src_system, src_component)
        stamps = signing.stream_timestamps
        known = stream in stamps
        last = stamps.get(stream)
        ours = signing.timestamp
        if self._check(msgbuf, src_system, src_component):
            self._bad_signed = False
            return True
        # refused: the stream and our own timestamp stay as they were
        if known:
            stamps[stream] = last
        else:
            stamps.pop(stream, None)
        signing.timestamp = ours
        ts = frame_timestamp(msgbuf)
        c = self.counters
        if known and ts <= last:
            c.replayed += 1
        elif not known and ts + NEW_STREAM_WINDOW < ours:
            c.stale += 1
        else:
            c.forged += 1
        self._bad_signed = True
        return False

    def allow_unsigned(self, _mav, msg_id: int) -> bool:
        bad_signed, self._bad_signed = self._bad_signed, False
        if msg_id in self.allow:
            self.counters.allowed_unsigned += 1
            return True
        if not bad_signed:
            self.counters.unsigned += 1
        return False


def enable(mav, key: bytes, timestamp: int, link_id: int = 0, sign_outgoing: bool = True) -> None:
    """Set ``key`` on a pymavlink ``MAVLink`` (what ``mavutil``'s ``setup_signing`` does for a connection):
    outgoing frames signed with ``link_id`` from ``timestamp`` on, incoming ones checked."""
    if len(key) != KEY_LEN:
        raise SigningKeyError(f"a signing key has {KEY_LEN} bytes, got {len(key)}")
    s = mav.signing
    s.secret_key = bytes(key)
    s.sign_outgoing = sign_outgoing
    s.link_id = link_id
    s.timestamp = max(s.timestamp, timestamp)


def disable(mav) -> None:
    s = mav.signing
    s.secret_key = None
    s.sign_outgoing = False
    s.stream_timestamps.clear()


def is_disable_request(secret_key, initial_timestamp: int) -> bool:
    """SETUP_SIGNING with an all-zero key and a zero timestamp turns signing off (common.xml)."""
    return initial_timestamp == 0 and not any(secret_key)


def was_signed(msg) -> bool:
    """The frame ``msg`` was decoded from carried a signature (a signed link refuses the bad ones)."""
    return bool(msg.get_header().incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED)
