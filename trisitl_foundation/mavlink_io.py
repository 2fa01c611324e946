"""A thin MAVLink-over-UDP endpoint on a raw non-blocking socket.

pymavlink packs and parses every message (never hand-packed); the socket is
read directly rather than through ``mavutil``'s select loop, which costs
60-200 us per round trip here (docs/performance.md, "The wire").

Each datagram is parsed on its own with robust parsing, so a truncated or
garbage datagram yields nothing (it is counted in ``bad_datagrams``) and
cannot corrupt the parse of the next one.
"""

from __future__ import annotations

import math
import os
import select
import socket
import time
from typing import TYPE_CHECKING, Callable, TypeAlias

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported: speak MAVLink 2

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from trisitl_foundation import cpu  # noqa: E402

if TYPE_CHECKING:
    from trisitl_foundation import signing

MAVLinkMessage: TypeAlias = mavlink.MAVLink_message
Address = tuple[str, int]

# Messages decoded on the fast path: the HIL traffic of every lockstep step. Anything else (and anything
# unusual: MAVLink 1, signed frames, unknown ids) goes through pymavlink's own MAVLink.decode.
FAST_DECODE_IDS = (
    mavlink.MAVLINK_MSG_ID_HIL_SENSOR,
    mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
    mavlink.MAVLINK_MSG_ID_HIL_GPS,
    mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS,
)


class _FrameLayout:
    """What pymavlink's ``MAVLink.decode`` works out from a message class on every call, worked out once:
    the class's own ``struct.Struct`` (``unpacker``), CRC extra, and where each constructor argument sits
    in the unpacked tuple (``orders``/``lengths``: wire order is by field size, arguments by declaration)."""

    __slots__ = ("cls", "unpack", "size", "crc_extra", "pick", "simple", "has_bytes")

    def __init__(self, cls):
        self.cls = cls
        self.unpack = cls.unpacker.unpack
        self.size = cls.unpacker.size
        self.crc_extra = bytes((cls.crc_extra,))
        lengths, orders = cls.lengths, cls.orders
        self.simple = sum(lengths) == len(lengths)
        pick = []
        for order in orders:
            n = lengths[order]
            tip = sum(lengths[:order])
            pick.append((tip, n))
        self.pick = tuple(pick)
        self.has_bytes = "char" in cls.fieldtypes

    def fields(self, t: tuple) -> list:
        if self.simple:
            return [t[tip] for tip, _ in self.pick]
        out = []
        for tip, n in self.pick:
            f = t[tip]
            out.append(f if n == 1 or isinstance(f, bytes) else list(t[tip : tip + n]))
        return out


_LAYOUTS = {i: _FrameLayout(mavlink.mavlink_map[i]) for i in FAST_DECODE_IDS}
_x25crc = mavlink.x25crc
_Header = mavlink.MAVLink_header


PEER_TIMEOUT_S = 10.0  # s of wall time: a peer that has sent nothing parseable for this long is forgotten
QUIET_S = 2.0  # s of wall time: a peer that never sent a HEARTBEAT and is silent this long gets no broadcasts
PEER_CHECK_S = 0.25  # s of wall time between two looks at the peers' silence
MAX_PEERS = 16  # peers remembered at once; a new one beyond them replaces the longest silent


def parse_robust(parser, data: bytes) -> list[MAVLinkMessage]:
    """Every message pymavlink's robust ``parser`` finds in one datagram, BAD_DATA included (its state reset
    first: a datagram is whole, nothing carries over); [] when pymavlink raises on garbage."""
    parser.buf = bytearray()
    parser.buf_index = 0
    parser.expected_length = mavlink.HEADER_LEN_V1 + 2
    parser.have_prefix_error = False
    try:
        return parser.parse_buffer(data) or []
    except Exception:  # pymavlink raises MAVError (and occasionally struct.error) on garbage
        return []


class UdpLink:
    """One UDP socket; sends to a default remote and answers any peer that talks to it.

    Peers (senders of a parseable datagram) are remembered as destinations for
    ``send``, at most ``max_peers`` of them, each until ``peer_timeout`` s of
    wall time pass without a datagram from it: a peer that went away stops
    costing a ``sendto`` per message, and a flood of senders cannot pin the
    process. Wall time, not the simulation's: whether a peer is still there is
    a matter of the network (a ground station's heartbeat is 1 Hz of its own
    clock, 20 or more simulated seconds apart at ``--speed max``).

    A peer that never sent a HEARTBEAT (a script, not a ground station) gets
    what is sent to every destination only while it talks: once it has been
    silent ``quiet_after`` s it is left out of them (not forgotten) until it
    sends again. A script that stopped reading its socket would otherwise have
    its receive buffer filled with telemetry in a few seconds (about 250
    datagrams fit in Linux's default 208 KiB), and the kernel would drop the
    answers meant for it. An answer (``send`` to its address) always goes."""

    def __init__(
        self,
        bind: Address,
        remote: Address | None = None,
        system_id: int = 1,
        component_id: int = 1,
        on_traffic: Callable[[bytes, bool], None] | None = None,
        remember_peers: bool = True,
        also: tuple[Address, ...] = (),
        peer_timeout: float = PEER_TIMEOUT_S,
        max_peers: int = MAX_PEERS,
        quiet_after: float = QUIET_S,
    ):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(bind)
        except OSError as exc:
            self.sock.close()
            raise OSError(exc.errno, f"cannot bind UDP {bind[0]}:{bind[1]}: {exc.strerror}") from exc
        self.sock.setblocking(False)
        self._init_state(
            self.sock.getsockname(),
            remote,
            system_id,
            component_id,
            on_traffic,
            remember_peers,
            also,
            peer_timeout,
            max_peers,
            quiet_after,
        )

    def _init_state(
        self,
        local: Address,
        remote: Address | None,
        system_id: int,
        component_id: int,
        on_traffic,
        remember_peers: bool,
        also: tuple,
        peer_timeout: float = PEER_TIMEOUT_S,
        max_peers: int = MAX_PEERS,
        quiet_after: float = QUIET_S,
    ) -> None:
        """Everything but the socket (a socket-less link in a test starts here)."""
        self.local = local
        self.remote = remote  # the default destination; ``also``: more of them (a fleet's shared GCS port)
        self.also = tuple(a for a in also if a != remote)
        self.peers: dict[Address, float] = {}
        self._dests: tuple[Address, ...] | None = None  # destinations(), kept until a new peer appears
        self.remember_peers = remember_peers
        self.peer_timeout = peer_timeout
        self.max_peers = max_peers
        self.peers_expired = 0  # forgotten after peer_timeout of silence
        self.peers_displaced = 0  # forgotten to make room for a new one
        self.quiet_after = quiet_after
        self.announced: set[Address] = set()  # peers that sent a HEARTBEAT (ground stations)
        self.quiet: frozenset[Address] = frozenset()  # peers left out of destinations() (silent, never a HEARTBEAT)
        self._expiry_due = 0.0
        self.mav = mavlink.MAVLink(None, system_id, component_id)
        self.mav.robust_parsing = True
        self._parser = mavlink.MAVLink(None, 0, 0)
        self._parser.robust_parsing = True
        self.on_traffic = on_traffic  # (one message's bytes, incoming) -> None, e.g. a .tlog writer
        self.bad_datagrams = 0
        self.sent = 0
        # message ids nobody on this link reads (e.g. HIL_STATE_QUATERNION when the autopilot runs its EKF):
        # their frames are not decoded, only handed to on_traffic as they came (a .tlog keeps them)
        self.undecoded: frozenset[int] = frozenset()
        self._raw: list[bytes] = []
        self.signing_guard: signing.StreamGuard | None = (
            None  # a StreamGuard once sign() set a key (trisitl_foundation.signing)
        )
        # the last undecoded frame of each such id (decoded if wanted), from the default remote only when there is one
        self.latest_raw: dict[int, bytes] = {}

    # ------------------------------------------------------------------ send
    def pack(self, msg: MAVLinkMessage) -> bytes:
        return msg.pack(self.mav)

    def send(self, msg: MAVLinkMessage, addr: Address | None = None) -> bytes:
        """Pack once; send to ``addr``, else to the remote and every known peer."""
        buf = msg.pack(self.mav)
        self.send_bytes(buf, addr)
        return buf

    def send_bytes(self, buf: bytes, addr: Address | None = None) -> None:
        targets = (addr,) if addr is not None else (self._dests or self.destinations())
        for a in targets:
            try:
                self.sock.sendto(buf, a)
            except OSError:
                pass  # nobody listening (ECONNREFUSED) or buffer full: UDP gives no guarantee anyway
        if targets:
            self.sent += 1
            if self.on_traffic is not None:
                self.on_traffic(buf, False)

    def destinations(self) -> tuple[Address, ...]:
        quiet = self.quiet
        out = [a for a in self.peers if a not in quiet]
        for a in (self.remote, *self.also):
            if a is not None and a not in out:
                out.append(a)
        self._dests = tuple(out)
        return self._dests

    def sign(self, key: bytes | None, timestamp: int = 0, link_id: int = 0) -> None:
        """MAVLink 2 signing with ``key`` (32 bytes; None: off): every frame sent is signed (``link_id``,
        timestamps from ``timestamp`` on), every frame received is checked by pymavlink under the accept rules
        of :mod:`trisitl_foundation.signing` (its ``signing_guard`` counts the refusals). Sender and parser
        share one signing state, so an accepted frame's newer timestamp moves ours, as the guide asks."""
        from trisitl_foundation import signing

        self._parser.signing = self.mav.signing
        if key is None:
            signing.disable(self.mav)
            return
        signing.enable(self.mav, key, timestamp, link_id)
        if self.signing_guard is None:
            self.signing_guard = signing.StreamGuard(self._parser)

    # --------------------------------------------------------------- receive
    def parse_datagram(self, data: bytes) -> list[MAVLinkMessage]:
        """The messages of one datagram. Fast path: split the datagram at the frame
        lengths its headers give and let pymavlink decode (and CRC-check) each frame,
        which skips the byte-by-byte parser state machine (30 us -> 21 us for the
        plant's three messages); anything unusual goes the robust way. A signed link
        parses robustly only: each frame's signature is checked once (a second pass
        would see its own timestamp again and call it a replay)."""
        if not self._fast_ok:
            return self._parse_robust(data)
        try:
            out = []
            i, n = 0, len(data)
            decode = self._parser.decode
            while i < n:
                magic = data[i]
                if magic == 0xFD and i + 10 <= n:
                    flags = data[i + 2]
                    if flags & ~mavlink.MAVLINK_IFLAG_SIGNED:  # a flag we do not understand: the spec says drop it
                        raise ValueError("unknown incompat_flags")
                    size = 12 + data[i + 1] + (13 if flags & 0x01 else 0)
                    if i + size > n:
                        raise ValueError("truncated")
                    msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
                    if msgid in self.undecoded:
                        self._raw.append(data[i : i + size])
                        i += size
                        continue
                    layout = _LAYOUTS.get(msgid)
                    if layout is not None and flags == 0:
                        out.append(self._decode_fast(layout, data, i, size))
                    else:
                        out.append(decode(bytearray(data[i : i + size])))
                elif magic == 0xFE and i + 2 <= n:
                    size = 8 + data[i + 1]
                    if i + size > n:
                        raise ValueError("truncated")
                    out.append(decode(bytearray(data[i : i + size])))
                else:
                    raise ValueError("not a frame start")
                i += size
            if out or self._raw:
                return out
        except Exception:
            pass
        self._raw.clear()
        return self._parse_robust(data)

    @property
    def _fast_ok(self) -> bool:
        """The fast path skips nothing pymavlink would check: no signing set up on this parser."""
        return self._parser.signing.secret_key is None

    @staticmethod
    def _decode_fast(layout: _FrameLayout, data: bytes, i: int, size: int) -> MAVLinkMessage:
        """``MAVLink.decode`` of one unsigned MAVLink 2 frame of a HIL message, without its per-call set-up:
        the same checks (CRC with the message's CRC extra, through pymavlink's x25crc), pymavlink's own
        struct for the payload, the message built by its class. Raises ValueError where decode raises
        MAVError (the caller then parses the datagram the robust way)."""
        end = i + size
        mlen = data[i + 1]
        crc = data[end - 2] | data[end - 1] << 8
        if crc != _x25crc(data[i + 1 : end - 2] + layout.crc_extra).crc and not mavlink.MAVLINK_IGNORE_CRC:
            raise ValueError("bad CRC")
        payload = data[i + 10 : end - 2]
        if mlen < layout.size:  # MAVLink 2 strips trailing zero bytes: put them back
            payload += bytes(layout.size - mlen)
        elif mlen > layout.size:
            payload = payload[: layout.size]
        fields = layout.fields(layout.unpack(payload))
        if layout.has_bytes:
            fields = [f.rstrip(b"\x00") if isinstance(f, bytes) else f for f in fields]
        m = layout.cls(*fields)
        msgbuf = bytearray(data[i:end])
        m._msgbuf = msgbuf
        m._payload = msgbuf[6:-2]
        m._crc = crc
        m._header = _Header(
            data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16,
            0,
            data[i + 3],
            mlen,
            data[i + 4],
            data[i + 5],
            data[i + 6],
        )
        return m

    def _parse_robust(self, data: bytes) -> list[MAVLinkMessage]:
        msgs = parse_robust(self._parser, data)
        good = [m for m in msgs if m.get_type() != "BAD_DATA"]
        if len(good) != len(msgs) or not good:
            self.bad_datagrams += 1
        return good

    def _new_peer(self, t: float) -> None:
        self._dests = None
        if len(self.peers) >= self.max_peers:
            self.expire(t)
            if len(self.peers) >= self.max_peers:  # all alive: the longest silent one makes room
                gone = min(self.peers, key=self.peers.__getitem__)
                del self.peers[gone]
                self.announced.discard(gone)
                self.peers_displaced += 1

    def _heard(self, addr: Address, msgs: list[MAVLinkMessage], t: float) -> None:
        """``addr`` sent ``msgs`` at ``t``: a peer (again), announced by a HEARTBEAT, no longer quiet."""
        if addr not in self.peers:
            self._new_peer(t)
        if addr in self.quiet:
            self.quiet = self.quiet - {addr}
            self._dests = None
        self.peers[addr] = t
        if addr not in self.announced and any(m.get_msgId() == 0 for m in msgs):  # HEARTBEAT
            self.announced.add(addr)

    def expire(self, now: float | None = None) -> int:
        """Forget the peers silent for ``peer_timeout`` s, leave out of the destinations those silent for
        ``quiet_after`` s that never sent a HEARTBEAT; how many were forgotten."""
        now = time.monotonic() if now is None else now
        self._expiry_due = now + PEER_CHECK_S
        old = [a for a, t in self.peers.items() if now - t > self.peer_timeout]
        for a in old:
            del self.peers[a]
            self.announced.discard(a)
        if old:
            self._dests = None
            self.peers_expired += len(old)
        quiet = frozenset(a for a, t in self.peers.items() if a not in self.announced and now - t > self.quiet_after)
        if quiet != self.quiet:
            self.quiet = quiet
            self._dests = None
        return len(old)

    def poll(self, now: float | None = None, limit: int = 0) -> list[tuple[MAVLinkMessage, Address]]:
        """Everything queued on the socket right now (non-blocking); ``limit`` > 0: at most that many
        datagrams (a lockstep peer sends one per step: reading it alone spares the failing ``recvfrom``
        that ends a drain, 3 us, on the critical path)."""
        out: list[tuple[MAVLinkMessage, Address]] = []
        left = limit
        if self.peers:  # a look at the peers' silence at most once a second
            t = time.monotonic() if now is None else now
            if t >= self._expiry_due:
                self.expire(t)
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ECONNREFUSED reported for an earlier send
                continue
            msgs = self.parse_datagram(data)
            if self._raw:
                if self.remote is None or addr == self.remote:  # kept only from the paired peer (a plant's truth)
                    for raw in self._raw:
                        self.latest_raw[raw[7] | raw[8] << 8 | raw[9] << 16] = raw
                if self.on_traffic is not None:
                    for raw in self._raw:
                        self.on_traffic(raw, True)
                self._raw.clear()
            if msgs:
                if self.remember_peers:
                    self._heard(addr, msgs, time.monotonic() if now is None else now)
                if self.on_traffic is not None:
                    for m in msgs:  # one record per message: a datagram may carry several
                        self.on_traffic(m.get_msgbuf(), True)
                out.extend((m, addr) for m in msgs)
            if left:
                left -= 1
                if not left:
                    break
        return out

    def wait(self, timeout: float) -> bool:
        """Block until a datagram is readable or ``timeout`` (s) passes."""
        r, _, _ = select.select([self.sock], [], [], max(0.0, timeout))
        return bool(r)

    def readable(self) -> bool:
        """A datagram is queued (a non-blocking peek: no syscall beyond one recv)."""
        try:
            self.sock.recvfrom(1, socket.MSG_PEEK)
            return True
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            return True  # an error is queued: poll() clears it

    def close(self) -> None:
        self.sock.close()


class PeerWait:
    """Wait for a lockstep peer's datagram without keeping a core busy when other work wants it.

    ``wait(timeout)`` spins (a zero-timeout ``poll``) for up to ``spin`` seconds, then blocks in ``poll``.
    A wake-up from a blocking wait costs tens to hundreds of microseconds here, as much as a whole round
    trip, and once one side of a pair blocks the other's waits grow by that wake-up and it blocks too: so
    a pair with a core each spins long (SPIN_LONG, longer than the peer's slowest usual step). When the
    machine has more runnable tasks than cores (several pairs at ``--speed max``, other work) a spinning
    process only takes the core its peer, or another pair, needs: then the spin is short (SPIN_SHORT,
    for an answer already on its way) and the wait blocks. Which it is comes from the kernel's count of
    runnable tasks (``/proc/loadavg``, read every SAMPLE_EVERY waits, ~2 us): while we wait our peer is
    running (computing our answer), so more than ``cores`` runnable tasks means someone else wants a core.
    Where it cannot be read the spin stays short. A peer that paces itself (a plant at ``--speed 1`` or
    ``2`` sends a sample every few milliseconds of wall time) is not worth a spin either: when more than a
    quarter of the last SAMPLE_EVERY waits outlasted PACED_WAIT (a step's datagrams come in twos or
    threes, the first after the pace's gap, the others at once; in lockstep at full speed a wait that long
    is a garbage collection's or a GPS fusion's, one in dozens), the spin is short as well, and the
    process sleeps through the gap instead of burning a core on it. Only wall time changes with the choice, never what
    is received: lockstep and pacing stay deterministic.

    ``sockets``: the first is the peer's; any others (ground-station links) end the wait too; ``ready``
    lists the (fd, events) of the last wait. ``busy``: spin only, never block (``--busy-poll``). A process
    confined to one core (``--cpu``: its peer pinned with it, :mod:`trisitl_foundation.cpu`) never spins: a spin
    there only keeps the peer from answering."""

    SPIN_LONG = 2e-3  # s: uncontended, longer than the peer's slow steps (GPS fusion, a garbage collection)
    SPIN_SHORT = 20e-6  # s: contended: only an answer already in flight
    SAMPLE_EVERY = 32  # waits between two looks at the runnable count
    PACED_WAIT = SPIN_LONG  # s: a wait the long spin would not have caught; in lockstep a step takes 0.05-0.3 ms
    # (and a blocking wait's wake-up 0.1-0.3 ms more: a shorter threshold would keep a lockstep pair blocking)

    def __init__(self, sockets, busy: bool = False):
        self._poll = select.poll()
        for s in sockets:
            self._poll.register(s.fileno(), select.POLLIN)
        self.busy = busy
        self.spin = math.inf if busy else self.SPIN_SHORT
        self.cores = len(cpu.available())
        self.pinned = self.cores == 1 and not busy
        if self.pinned:
            self.spin = 0.0
        try:
            self._loadavg = None if busy or self.pinned else os.open("/proc/loadavg", os.O_RDONLY)
        except OSError:
            self._loadavg = None
        self._count = self.SAMPLE_EVERY  # look at the first wait
        self.spun = 0  # waits ended while spinning
        self.blocked = 0  # waits that blocked
        self.contended = 0  # looks that found more runnable tasks than cores
        self.looks = 0
        self.paced = 0  # looks that found more than a quarter of the waits longer than PACED_WAIT
        self._long = 0  # waits longer than PACED_WAIT since the last look
        self.ready: list = []

    def runnable(self) -> int | None:
        """The kernel's count of runnable tasks now (this one included), or None."""
        if self._loadavg is None:
            return None
        try:
            return int(os.pread(self._loadavg, 64, 0).split()[3].split(b"/")[0])
        except (OSError, ValueError, IndexError):
            return None

    def _look(self) -> None:
        self._count, long_waits, self._long = 0, self._long, 0
        n = self.runnable()
        if n is None:
            return
        self.looks += 1
        if 4 * long_waits > self.SAMPLE_EVERY:
            self.spin = self.SPIN_SHORT
            self.paced += 1
        elif n <= self.cores:
            self.spin = self.SPIN_LONG
        else:
            self.spin = self.SPIN_SHORT
            self.contended += 1

    def wait(self, timeout: float) -> bool:
        """Until a socket is readable (True, ``ready`` says which) or ``timeout`` s pass (False)."""
        if self._loadavg is not None:
            self._count += 1
            if self._count >= self.SAMPLE_EVERY:
                self._look()
        poll, mono = self._poll.poll, time.perf_counter
        t0 = mono()
        end = t0 + min(self.spin, timeout)
        while True:
            ready = poll(0)
            if ready:
                self.ready = ready
                self.spun += 1  # within the spin: never longer than PACED_WAIT
                return True
            if mono() >= end:
                break
        rest = timeout - (mono() - t0)
        ready = poll(max(0, math.ceil(rest * 1000.0))) if rest > 0.0 else []
        self.ready = ready
        self.blocked += 1
        if mono() - t0 > self.PACED_WAIT:
            self._long += 1
        return bool(ready)

    def close(self) -> None:
        if self._loadavg is not None:
            os.close(self._loadavg)
            self._loadavg = None
