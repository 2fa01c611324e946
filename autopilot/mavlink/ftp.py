"""MAVLink FTP server (FILE_TRANSFER_PROTOCOL) over the vehicle's folder (:mod:`.vehicle_files`).

:class:`FtpServer` is the session and opcode state machine: payload bytes in,
payload bytes out, no sockets (tests drive it directly). :class:`FtpProtocol`
routes FILE_TRANSFER_PROTOCOL to it and streams its bursts, a bounded number
of packets per pump (:mod:`.file_services`).

As the MAVLink FTP spec says: an answer's sequence number is the request's
plus one; a request received again (same bytes, same sequence number) gets
the same answer again, not a second execution; a burst read streams ACKs with
consecutive sequence numbers, the last flagged ``burst_complete``; a burst is
at most :data:`BURST_PACKETS` long (as ArduPilot bounds it: a client asks for
the next from where the last packet ended, which paces the transfer to what it
reads; PX4 sends the whole file in one burst); a read at
or past the end is NAK EOF; an unknown opcode is NAK UnknownCommand.

Served: TerminateSession, ResetSessions, ListDirectory, OpenFileRO, ReadFile,
BurstReadFile, CalcFileCRC32 (PX4's CRC-32: zlib's polynomial, initial value
0, no final inversion, which MAVSDK's ``are_files_identical`` computes), and
RemoveFile of a finished flight log while disarmed. The tree is otherwise
read-only: CreateFile, OpenFileWO, TruncateFile, CreateDirectory,
RemoveDirectory and Rename are NAK FileProtected, WriteFile NAK
InvalidSession (no session is ever open for writing). At most
:data:`MAX_SESSIONS` files are open at once (NAK NoSessionsAvailable); an
OpenFileRO gets the session number it carries when that one is free.
A session reads the file as it was when opened (the log being written keeps
growing; its session ends at the size OpenFileRO reported).
"""

from __future__ import annotations

import math
import struct
import time
import zlib
from pathlib import Path
from typing import BinaryIO, Callable, NamedTuple, cast

from trisitl_foundation.mavlink_io import mavlink

from autopilot.mavlink.log_protocol import send_unlogged
from autopilot.mavlink.vehicle_files import NotInTree, PathRefused, VehicleFiles, split_path

HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst_complete, padding, offset
MAX_DATA = 251 - HEADER.size  # 239
MAX_SESSIONS = 4
BURST_PACKETS = 64  # packets in one burst: the client asks for the next (paced by what it reads)

# opcodes
(
    NONE,
    TERMINATE,
    RESET,
    LIST,
    OPEN_RO,
    READ,
    CREATE,
    WRITE,
    REMOVE,
    MKDIR,
    RMDIR,
    OPEN_WO,
    TRUNCATE,
    RENAME,
    CRC32,
    BURST,
) = range(16)
ACK, NAK = 128, 129
# NAK error codes (data[0])
(
    FAIL,
    FAIL_ERRNO,
    INVALID_DATA_SIZE,
    INVALID_SESSION,
    NO_SESSIONS,
    EOF,
    UNKNOWN_COMMAND,
    FILE_EXISTS,
    FILE_PROTECTED,
    FILE_NOT_FOUND,
) = range(1, 11)
READ_ONLY_TREE = (CREATE, MKDIR, RMDIR, OPEN_WO, TRUNCATE, RENAME)


class Request(NamedTuple):
    seq: int
    session: int
    opcode: int
    size: int
    req_opcode: int
    burst_complete: int
    offset: int
    data: bytes

    def path(self) -> str:
        return self.data[: self.size].split(b"\x00", 1)[0].decode("utf-8", "replace")


def decode(payload: bytes) -> Request:
    payload = bytes(payload).ljust(HEADER.size, b"\x00")
    seq, session, opcode, size, req_opcode, burst, _pad, offset = HEADER.unpack_from(payload)
    return Request(seq, session, opcode, size, req_opcode, burst, offset, payload[HEADER.size : HEADER.size + MAX_DATA])


def encode(
    seq: int, session: int, opcode: int, req_opcode: int, offset: int = 0, data: bytes = b"", burst_complete: int = 0
) -> bytes:
    return HEADER.pack(seq & 0xFFFF, session, opcode, len(data), req_opcode, burst_complete, 0, offset) + data


def crc32_px4(chunks) -> int:
    """PX4's file CRC: the reflected 0xEDB88320 table, register starting at 0, no final inversion."""
    reg = 0
    for chunk in chunks:
        reg = ~zlib.crc32(chunk, ~reg & 0xFFFFFFFF) & 0xFFFFFFFF
    return reg


class OpenFile:
    """A file as it was when opened: a real file read at its size then, or a virtual file's bytes."""

    def __init__(self, path: Path | None = None, data: bytes | None = None):
        self.data = data
        self.fh: BinaryIO | None = None
        if data is None:
            path = cast(Path, path)  # a real file: its path given
            self.fh = open(path, "rb")
            self.size = min(Path(path).stat().st_size, 0xFFFFFFFF)
        else:
            self.size = len(data)

    def read(self, offset: int, n: int) -> bytes:
        n = max(0, min(n, self.size - offset))
        if self.data is not None:
            return self.data[offset : offset + n]
        fh = cast(BinaryIO, self.fh)  # no data: the file opened
        fh.seek(offset)
        return fh.read(n)

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()


class Burst:
    __slots__ = ("client", "session", "seq", "offset", "chunk", "left")

    def __init__(self, client, session: int, seq: int, offset: int, chunk: int):
        self.client, self.session, self.seq, self.offset, self.chunk = client, session, seq, offset, chunk
        self.left = BURST_PACKETS


class FtpServer:
    """``armed()``: whether the vehicle is armed (removing a log is refused then)."""

    def __init__(self, tree: VehicleFiles, armed: Callable[[], bool], max_sessions: int = MAX_SESSIONS):
        self.tree = tree
        self.armed = armed
        self.max_sessions = max_sessions
        self.sessions: dict[int, OpenFile] = {}
        self.bursts: dict[int, Burst] = {}  # by session
        self._last: dict = {}  # client -> (request bytes, answer bytes)

    @property
    def busy(self) -> bool:
        return bool(self.bursts)

    # ------------------------------------------------------------ requests
    def handle(self, client, payload: bytes) -> list[bytes]:
        """The answers to one request from ``client`` (any hashable key of who sent it)."""
        req = decode(payload)
        key = (
            HEADER.pack(req.seq, req.session, req.opcode, req.size, req.req_opcode, 0, 0, req.offset)
            + req.data[: req.size]
        )
        last = self._last.get(client)
        if last is not None and last[0] == key and req.opcode != BURST:
            return [last[1]]  # the same request again: the answer was lost, send it again
        answer = self._execute(client, req)
        if answer is None:
            return []
        self._last[client] = (key, answer)
        return [answer]

    def _ack(self, req: Request, data: bytes = b"", offset: int | None = None, session: int | None = None) -> bytes:
        return encode(
            req.seq + 1,
            req.session if session is None else session,
            ACK,
            req.opcode,
            req.offset if offset is None else offset,
            data,
        )

    def _nak(self, req: Request, error: int) -> bytes:
        return encode(req.seq + 1, req.session, NAK, req.opcode, req.offset, bytes((error,)))

    def _execute(self, client, req: Request) -> bytes | None:
        op = req.opcode
        try:
            if op == NONE:
                return self._ack(req)
            if op == TERMINATE:
                return self._terminate(req)
            if op == RESET:
                for s in list(self.sessions):
                    self._close(s)
                return self._ack(req)
            if op == LIST:
                return self._list(req)
            if op == OPEN_RO:
                return self._open(req)
            if op == READ:
                return self._read(req)
            if op == BURST:
                return self._burst(client, req)
            if op == CRC32:
                return self._crc(req)
            if op == REMOVE:
                return self._remove(req)
            if op in READ_ONLY_TREE:
                split_path(req.path())  # a path out of the tree is refused the same way
                return self._nak(req, FILE_PROTECTED)
            if op == WRITE:
                return self._nak(req, INVALID_SESSION)
            return self._nak(req, UNKNOWN_COMMAND)
        except PathRefused:
            return self._nak(req, FILE_PROTECTED)
        except NotInTree:
            return self._nak(req, FILE_NOT_FOUND)
        except OSError:
            return self._nak(req, FAIL)

    def _terminate(self, req: Request) -> bytes:
        if req.session not in self.sessions:
            return self._nak(req, INVALID_SESSION)
        self._close(req.session)
        return self._ack(req)

    def _close(self, session: int) -> None:
        self.bursts.pop(session, None)
        f = self.sessions.pop(session, None)
        if f is not None:
            f.close()

    def _list(self, req: Request) -> bytes:
        entries = self.tree.listdir(split_path(req.path()))
        if req.offset >= len(entries):
            return self._nak(req, EOF)
        out = bytearray()
        for kind, name, size in entries[req.offset :]:
            text = (f"F{name}\t{size}" if kind == "F" else f"D{name}").encode() + b"\x00"
            if len(out) + len(text) > MAX_DATA:
                break
            out += text
        return self._ack(req, bytes(out))

    def _file(self, path: str) -> OpenFile:
        name, _, query = path.partition("?")
        parts = split_path(name)
        data = self.tree.read_all_virtual(parts, query)
        if data is not None:
            return OpenFile(data=data)
        return OpenFile(self.tree.real_file(parts))

    def _open(self, req: Request) -> bytes:
        if len(self.sessions) >= self.max_sessions:
            return self._nak(req, NO_SESSIONS)
        # the session number the client asked for when it is free (ArduPilot's way, which MAVProxy
        # 1.8.75 expects back: it names its sessions), else the lowest free one (PX4's way)
        sid = req.session if req.session not in self.sessions else min(set(range(256)) - set(self.sessions))
        f = self._file(req.path())
        self.sessions[sid] = f
        return self._ack(req, struct.pack("<I", f.size), offset=0, session=sid)

    @staticmethod
    def _chunk(req: Request) -> int:
        return req.size if 0 < req.size <= MAX_DATA else MAX_DATA

    def _read(self, req: Request) -> bytes:
        f = self.sessions.get(req.session)
        if f is None:
            return self._nak(req, INVALID_SESSION)
        if req.offset >= f.size:
            return self._nak(req, EOF)
        return self._ack(req, f.read(req.offset, self._chunk(req)))

    def _burst(self, client, req: Request) -> bytes | None:
        f = self.sessions.get(req.session)
        if f is None:
            return self._nak(req, INVALID_SESSION)
        if req.offset >= f.size:
            self.bursts.pop(req.session, None)
            return self._nak(req, EOF)
        self.bursts[req.session] = Burst(client, req.session, req.seq + 1, req.offset, self._chunk(req))
        return None  # the packets follow from pump()

    def _crc(self, req: Request) -> bytes:
        f = self._file(req.path())
        try:
            crc = crc32_px4(f.read(o, 1 << 16) for o in range(0, f.size, 1 << 16))
        finally:
            f.close()
        return self._ack(req, struct.pack("<I", crc))

    def _remove(self, req: Request) -> bytes:
        parts = split_path(req.path())
        path = self.tree.real_file(parts)
        if parts[0] not in ("logs", "fs") or self.tree.is_current(path):
            return self._nak(req, FILE_PROTECTED)  # the state is read-only; the log being written stays
        if self.armed():
            return self._nak(req, FAIL)
        path.unlink()
        return self._ack(req)

    # -------------------------------------------------------------- bursts
    def pump(self, budget: int) -> list[tuple[object, bytes]]:
        """Up to ``budget`` burst packets, (client, payload), shared between the bursts in progress."""
        out = []
        while budget > 0 and self.bursts:
            for session, b in list(self.bursts.items()):
                f = self.sessions[session]
                data = f.read(b.offset, b.chunk)
                b.left -= 1
                last = b.offset + len(data) >= f.size or b.left <= 0
                out.append((b.client, encode(b.seq, session, ACK, BURST, b.offset, data, int(last))))
                b.seq = (b.seq + 1) & 0xFFFF
                b.offset += len(data)
                budget -= 1
                if last:
                    del self.bursts[session]
                if budget <= 0:
                    break
        return out


class FtpProtocol:
    """FILE_TRANSFER_PROTOCOL on the ground-station links; ``pump()`` streams the bursts."""

    def __init__(self, server: FtpServer, links):
        self.server = server
        self.links = links
        self._peers: dict = {}

    def register(self) -> None:
        self.links.route("FILE_TRANSFER_PROTOCOL", self.on_ftp)

    @property
    def busy(self) -> bool:
        return self.server.busy

    def on_ftp(self, msg, peer) -> None:
        client = (peer.name, peer.addr, msg.get_srcSystem(), msg.get_srcComponent())
        self._peers[client] = peer
        for answer in self.server.handle(client, bytes(msg.payload)):
            self._send(client, answer)

    def _send(self, client, answer: bytes) -> None:
        msg = mavlink.MAVLink_file_transfer_protocol_message(0, client[2], client[3], answer.ljust(251, b"\x00"))
        send_unlogged(self._peers[client], msg)  # file data stays out of the flight log

    def pump(self, budget: int, deadline: float = math.inf) -> None:
        """Up to ``budget`` burst packets, until ``deadline`` (time.monotonic)."""
        for _ in range(budget):
            sent = self.server.pump(1)
            if not sent:
                break
            self._send(*sent[0])
            if time.monotonic() > deadline:
                break
