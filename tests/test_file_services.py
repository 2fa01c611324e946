"""The vehicle's files without sockets: the path sandbox, the FTP state machine, log listing and chunking,
the packed parameter file (checked with MAVProxy's/pymavlink's own decoder)."""

from __future__ import annotations

import os
import struct
import zlib

import pytest

from autopilot.mavlink import ftp
from autopilot.mavlink.ftp import FtpServer, decode, encode
from autopilot.mavlink.log_protocol import CHUNK, Chunker, log_entries
from autopilot.mavlink.param_pack import BLOCK, pack_params, pack_store
from autopilot.mavlink.vehicle_files import NotInTree, PathRefused, VehicleFiles, split_path
from autopilot.system.params import ParamStore

INSTANCE = 3


def _tlog(path, t_us: int, body: bytes) -> bytes:
    data = struct.pack(">Q", t_us) + body
    path.write_bytes(data)
    return data


@pytest.fixture
def tree(tmp_path):
    logs, state = tmp_path / "logs", tmp_path / "state"
    logs.mkdir()
    state.mkdir()
    old = _tlog(logs / f"2026-01-01_10-00-00_instance{INSTANCE}.tlog", 1_767_261_600_000_000, os.urandom(1000))
    cur = _tlog(logs / f"2026-01-02_10-00-00_instance{INSTANCE}.tlog", 1_767_348_000_000_000, os.urandom(5000))
    _tlog(logs / "2026-01-01_09-00-00_instance9.tlog", 0, b"another vehicle's")
    (state / "params.json").write_text('{"MIS_TAKEOFF_ALT": 3.0}\n')
    (tmp_path / "secret").write_text("outside")
    (logs / f"link_instance{INSTANCE}.tlog").symlink_to(tmp_path / "secret")
    params = ParamStore(1.12)
    files = VehicleFiles(
        state,
        logs / f"2026-01-02_10-00-00_instance{INSTANCE}.tlog",
        INSTANCE,
        params_pck=lambda q: pack_store(params, q),
    )
    files.contents = {"old": old, "current": cur}
    files.store = params
    return files


class Client:
    """Sends requests with consecutive sequence numbers, as a ground station does."""

    def __init__(self, server: FtpServer, key="gcs"):
        self.server, self.key, self.seq = server, key, 10

    def send(self, opcode, path: str = "", session=0, offset=0, size=None, data=None):
        payload = encode(self.seq, session, opcode, 0, offset, data if data is not None else path.encode())
        if size is not None:
            payload = payload[:4] + bytes((size,)) + payload[5:]
        self.last = payload
        self.seq += 1
        answers = [decode(a) for a in self.server.handle(self.key, payload)]
        return answers[0] if answers else None

    def resend(self):
        return [decode(a) for a in self.server.handle(self.key, self.last)]


def _nak(reply) -> int:
    assert reply.opcode == ftp.NAK, reply
    return reply.data[0]


# ------------------------------------------------------------------ the sandbox
def test_paths_are_split_inside_the_tree_and_dotdot_is_refused():
    assert split_path("/logs//a.tlog") == split_path("logs/a.tlog") == ("logs", "a.tlog")
    assert split_path("/") == split_path("") == split_path("./.") == ()
    for bad in ("../etc/passwd", "/logs/../../x", "logs/..", "a\\b", "a\x00b"):
        with pytest.raises(PathRefused):
            split_path(bad)


def test_absolute_escapes_and_symlinks_out_are_refused(tree):
    c = Client(FtpServer(tree, lambda: False))
    assert _nak(c.send(ftp.OPEN_RO, "/etc/passwd")) == ftp.FILE_NOT_FOUND
    assert _nak(c.send(ftp.OPEN_RO, "/logs/../../secret")) == ftp.FILE_PROTECTED
    assert _nak(c.send(ftp.OPEN_RO, f"/logs/link_instance{INSTANCE}.tlog")) == ftp.FILE_PROTECTED
    assert _nak(c.send(ftp.OPEN_RO, "/logs/2026-01-01_09-00-00_instance9.tlog")) == ftp.FILE_NOT_FOUND
    assert _nak(c.send(ftp.CRC32, "/state/../secret")) == ftp.FILE_PROTECTED


# ------------------------------------------------------------- the FTP machine
def test_list_the_root_and_the_logs(tree):
    c = Client(FtpServer(tree, lambda: False))
    r = c.send(ftp.LIST, "/")
    assert r.opcode == ftp.ACK and r.seq == c.seq and r.req_opcode == ftp.LIST
    assert r.data[: r.size].split(b"\x00")[:-1] == [b"D@PARAM", b"Dfs", b"Dlogs", b"Dstate"]
    r = c.send(ftp.LIST, "/logs")
    names = r.data[: r.size].split(b"\x00")[:-1]
    assert names == [
        f"F2026-01-01_10-00-00_instance{INSTANCE}.tlog\t1008".encode(),
        f"F2026-01-02_10-00-00_instance{INSTANCE}.tlog\t5008".encode(),
    ]  # no symlink out, no other vehicle
    assert _nak(c.send(ftp.LIST, "/logs", offset=2)) == ftp.EOF
    assert _nak(c.send(ftp.LIST, "/nope")) == ftp.FILE_NOT_FOUND


def test_open_read_resend_and_terminate(tree):
    c = Client(FtpServer(tree, lambda: False))
    r = c.send(ftp.OPEN_RO, f"/logs/2026-01-01_10-00-00_instance{INSTANCE}.tlog")
    assert r.opcode == ftp.ACK and struct.unpack("<I", r.data[:4])[0] == 1008
    session = r.session
    got = b""
    while True:
        r = c.send(ftp.READ, session=session, offset=len(got), size=200)
        if r.opcode == ftp.NAK:
            assert r.data[0] == ftp.EOF
            break
        assert r.offset == len(got) and r.size <= 200
        got += r.data[: r.size]
    assert got == tree.contents["old"]
    r1 = c.send(ftp.READ, session=session, offset=100, size=50)
    again = c.resend()  # the same request again: the same answer, same sequence number
    assert len(again) == 1 and again[0] == r1
    assert c.send(ftp.TERMINATE, session=session).opcode == ftp.ACK
    assert _nak(c.send(ftp.READ, session=session, offset=0)) == ftp.INVALID_SESSION
    assert _nak(c.send(ftp.TERMINATE, session=session)) == ftp.INVALID_SESSION


def test_burst_read_streams_the_file_with_consecutive_sequence_numbers(tree):
    server = FtpServer(tree, lambda: False)
    c = Client(server)
    session = c.send(ftp.OPEN_RO, f"/logs/2026-01-02_10-00-00_instance{INSTANCE}.tlog").session
    assert c.send(ftp.BURST, session=session, offset=0, size=239) is None  # the packets come from pump()
    first_seq = c.seq
    packets = []
    while server.busy:
        sent = server.pump(7)
        assert len(sent) <= 7
        packets += [decode(p) for _, p in sent]
    assert [p.seq for p in packets] == list(range(first_seq, first_seq + len(packets)))
    assert [p.burst_complete for p in packets] == [0] * (len(packets) - 1) + [1]
    assert b"".join(p.data[: p.size] for p in packets) == tree.contents["current"]
    assert len(packets) == 21  # 5008 bytes in 239-byte packets: one burst
    assert _nak(c.send(ftp.BURST, session=session, offset=5008)) == ftp.EOF
    c.send(ftp.BURST, session=session, offset=8, size=10)  # a long file: bursts of BURST_PACKETS
    packets = [decode(p) for _, p in server.pump(1000)]
    assert len(packets) == ftp.BURST_PACKETS and packets[-1].burst_complete == 1
    assert [p.offset for p in packets[:2]] == [8, 18] and not server.busy


def test_a_session_reads_the_file_as_opened(tree):
    c = Client(FtpServer(tree, lambda: False))
    session = c.send(ftp.OPEN_RO, f"/logs/2026-01-01_10-00-00_instance{INSTANCE}.tlog").session
    with open(tree.log_dir / f"2026-01-01_10-00-00_instance{INSTANCE}.tlog", "ab") as fh:
        fh.write(b"later")
    assert _nak(c.send(ftp.READ, session=session, offset=1008)) == ftp.EOF


def test_session_limit_reset_and_crc(tree):
    c = Client(FtpServer(tree, lambda: False, max_sessions=2))
    assert c.send(ftp.OPEN_RO, "/state/params.json").opcode == ftp.ACK
    assert c.send(ftp.OPEN_RO, "/state/params.json").opcode == ftp.ACK
    assert _nak(c.send(ftp.OPEN_RO, "/state/params.json")) == ftp.NO_SESSIONS
    assert c.send(ftp.RESET).opcode == ftp.ACK
    assert c.send(ftp.OPEN_RO, "/state/params.json").session == 0
    assert c.send(ftp.OPEN_RO, "/state/params.json", session=198).session == 198  # the client's number, free
    assert c.send(ftp.TERMINATE, session=198).opcode == ftp.ACK
    assert c.send(ftp.OPEN_RO, "/state/params.json", session=0).session == 1  # 0 is taken
    r = c.send(ftp.CRC32, f"/logs/2026-01-01_10-00-00_instance{INSTANCE}.tlog")
    reg = 0  # PX4's crc32part, bit by bit: reflected 0xEDB88320, register from 0, no final inversion
    for byte in tree.contents["old"]:
        reg ^= byte
        for _ in range(8):
            reg = (reg >> 1) ^ (0xEDB88320 if reg & 1 else 0)
    assert struct.unpack("<I", r.data[:4])[0] == reg
    assert reg != zlib.crc32(tree.contents["old"])


def test_writes_are_refused_and_unknown_opcodes_named(tree):
    armed = [True]
    c = Client(FtpServer(tree, lambda: armed[0]))
    old = f"/logs/2026-01-01_10-00-00_instance{INSTANCE}.tlog"
    for op in (ftp.CREATE, ftp.MKDIR, ftp.RMDIR, ftp.OPEN_WO, ftp.TRUNCATE, ftp.RENAME):
        assert _nak(c.send(op, "/logs/new")) == ftp.FILE_PROTECTED
    assert _nak(c.send(ftp.WRITE, session=0)) == ftp.INVALID_SESSION
    assert _nak(c.send(77)) == ftp.UNKNOWN_COMMAND
    assert _nak(c.send(ftp.REMOVE, "/state/params.json")) == ftp.FILE_PROTECTED
    assert _nak(c.send(ftp.REMOVE, f"/logs/2026-01-02_10-00-00_instance{INSTANCE}.tlog")) == ftp.FILE_PROTECTED
    assert _nak(c.send(ftp.REMOVE, old)) == ftp.FAIL  # armed
    armed[0] = False
    assert c.send(ftp.REMOVE, old).opcode == ftp.ACK
    assert not (tree.log_dir / old.split("/")[-1]).exists()


# ------------------------------------------------------------------ the logs
def test_logs_listed_oldest_first_with_start_time_and_size(tree):
    logs = tree.logs()
    assert [(e.id, e.path.name, e.time_utc, e.size) for e in logs] == [
        (0, f"2026-01-01_10-00-00_instance{INSTANCE}.tlog", 1_767_261_600, 1008),
        (1, f"2026-01-02_10-00-00_instance{INSTANCE}.tlog", 1_767_348_000, 5008),
    ]
    assert log_entries(logs, 0, 0xFFFF) == [(0, 2, 1, 1_767_261_600, 1008), (1, 2, 1, 1_767_348_000, 5008)]
    assert log_entries(logs, 1, 1) == [(1, 2, 1, 1_767_348_000, 5008)]
    assert log_entries([], 0, 0xFFFF) == [(0, 0, 0, 0, 0)]


def test_erase_keeps_the_log_being_written(tree):
    assert tree.erase_logs() == 1
    assert [e.path.name for e in tree.logs()] == [f"2026-01-02_10-00-00_instance{INSTANCE}.tlog"]


def test_chunks_cover_the_request_in_90_byte_pieces():
    c = Chunker(0, 0xFFFFFFFF, 1000)
    got = []
    while not c.done:
        part = c.take(4)
        assert len(part) <= 4
        got += part
    assert got[0] == (0, CHUNK) and got[-1] == (990, 10) and sum(n for _, n in got) == 1000
    assert all(a[0] + a[1] == b[0] for a, b in zip(got, got[1:]))
    assert Chunker(180, 95, 1000).take(10) == [(180, 90), (270, 5)]  # a re-request of what was missed
    end = Chunker(1000, 90, 1000)
    assert end.take(5) == [(1000, 0)] and end.done  # past the end: one count-0 LOG_DATA


# ------------------------------------------------------------- param.pck
def test_param_pck_decodes_with_pymavlink_and_never_straddles_a_block(tree):
    from pymavlink.mavftp import MAVFTP

    store = tree.store
    c = Client(FtpServer(tree, lambda: False))
    r = c.send(ftp.OPEN_RO, "/@PARAM/param.pck")
    data = pack_store(store)
    assert struct.unpack("<I", r.data[:4])[0] == len(data)
    decoded = MAVFTP.ftp_param_decode(data)
    assert [n.decode() for n, _, _ in decoded.params] == store.names()
    for name, value, ptype in decoded.params:
        assert value == pytest.approx(store[name.decode()], rel=1e-6)
        assert ptype == (3 if store.definition(name.decode()).kind == "int32" else 4)
    many = [(f"P{i:05d}_LONGNAME", True, i, 0) for i in range(200)]
    packed = pack_params(many)
    assert len(MAVFTP.ftp_param_decode(packed).params) == 200
    # each block decodes on its own: an entry starts right after the padding and ends inside its block
    for start in range(BLOCK, len(packed), BLOCK):
        assert packed[start - 1] == 0 or packed[start] != 0


def test_param_pck_with_defaults_and_a_slice():
    from pymavlink.mavftp import MAVFTP

    items = [("A_ONE", False, 1.5, 1.0), ("A_TWO", True, 7, 7), ("B", True, -3, 2)]
    d = MAVFTP.ftp_param_decode(pack_params(items, "withdefaults=1"))
    assert [(n, v) for n, v, _ in d.params] == [(b"A_ONE", 1.5), (b"A_TWO", 7), (b"B", -3)]
    assert [(n, v) for n, v, _ in d.defaults] == [(b"A_ONE", 1.0), (b"A_TWO", 7), (b"B", 2)]
    part = pack_params(items, "start=1&count=1")
    assert struct.unpack("<HHH", part[:6]) == (0x671B, 1, 3)


class _Wire:
    """A link and its socket, recording what the protocol sends (no socket)."""

    def __init__(self):
        self.sent = []
        self.sock = self

    def pack(self, msg):
        return msg

    def sendto(self, msg, addr):
        self.sent.append(msg)


class _Links:
    def __init__(self):
        self.said, self.replies, self.system_id = [], [], 1

    def route(self, *a, **k):
        pass

    def reply(self, peer, msg):
        self.replies.append(msg)

    def say_to(self, peer, severity, text):
        self.said.append(text)


def test_log_protocol_streams_queues_gap_requests_and_refuses_erase_when_armed(tree):
    from types import SimpleNamespace

    from autopilot.mavlink.log_protocol import LogProtocol

    wire, links, armed = _Wire(), _Links(), [False]
    peer = SimpleNamespace(link=wire, addr=("127.0.0.1", 1))
    p = LogProtocol(tree, links, lambda: armed[0])
    p.on_request_list(SimpleNamespace(start=0, end=0xFFFF), peer)
    assert [(m.id, m.num_logs, m.size) for m in links.replies] == [(0, 2, 1008), (1, 2, 5008)]
    p.on_request_data(SimpleNamespace(id=0, ofs=0, count=0xFFFFFFFF), peer)
    p.pump(3)
    # MAVProxy's way: several gap ranges at once, all served in turn behind the stream
    p.on_request_data(SimpleNamespace(id=0, ofs=90, count=90), peer)
    p.on_request_data(SimpleNamespace(id=0, ofs=900, count=108), peer)
    while p.busy:
        p.pump(5)
    got = [(m.ofs, m.count) for m in wire.sent]
    assert got[:12] == [(i * 90, 90) for i in range(11)] + [(990, 18)]
    assert got[12:] == [(90, 90), (900, 90), (990, 18)]
    assert b"".join(bytes(m.data[: m.count]) for m in wire.sent[:12]) == tree.contents["old"]
    armed[0] = True
    p.on_erase(SimpleNamespace(), peer)
    assert links.said == ["Log erase refused: armed"] and len(tree.logs()) == 2


def test_an_empty_log_is_not_listed_and_erase_removes_it(tree):
    """A vehicle killed before its first flush leaves a log without a byte: not a LOG_ENTRY (MAVSDK's LogFiles
    refuses to download a zero-size entry), the ids stay 0..N-1 without a gap, and LOG_ERASE removes it."""
    empty = tree.log_dir / f"2026-01-01_12-00-00_instance{INSTANCE}.tlog"
    empty.write_bytes(b"")
    assert [(e.id, e.path.name) for e in tree.logs()] == [
        (0, f"2026-01-01_10-00-00_instance{INSTANCE}.tlog"),
        (1, f"2026-01-02_10-00-00_instance{INSTANCE}.tlog"),
    ]
    assert [e.size for e in tree.logs(empty=True)] == [1008, 0, 5008]
    assert tree.erase_logs() == 2 and not empty.exists()


def test_ulog_files_listed_and_served_where_px4_keeps_them(tmp_path):
    """serve="ulg": LOG_* lists LOG_DIR/YYYY-MM-DD/HH_MM_SS.ulg oldest first (dated folder, then time), time_utc
    from the name, an empty file left out (erase removes it), never the one being written erased; FTP shows
    them under /fs/microsd/log/; other folders and files are not in the tree."""
    root, state = tmp_path / "log", tmp_path / "state"
    state.mkdir()
    files = {
        "2026-01-02/09_00_00.ulg": b"U" * 700,
        "2026-01-01/23_59_59.ulg": b"U" * 300,
        "2026-01-02/10_00_00.ulg": b"",
        "2026-01-02/10_00_00_1.ulg": b"U" * 50,
    }
    for rel, data in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(data)
    (root / "notes").mkdir()
    (root / "notes" / "x.ulg").write_bytes(b"U")  # not a dated folder
    (root / "2026-01-02" / "readme.txt").write_text("not a log")
    current = root / "2026-01-02/10_00_00_1.ulg"
    tree = VehicleFiles(state, None, INSTANCE, ulog_root=root, ulog_current=lambda: current, serve="ulg")
    logs = tree.logs()
    assert [(e.id, e.path.relative_to(root).as_posix(), e.size) for e in logs] == [
        (0, "2026-01-01/23_59_59.ulg", 300),
        (1, "2026-01-02/09_00_00.ulg", 700),
        (2, "2026-01-02/10_00_00_1.ulg", 50),
    ]
    assert logs[0].time_utc == 1_767_311_999  # 2026-01-01 23:59:59 UTC
    assert log_entries(logs, 0, 0xFFFF) == [
        (0, 3, 2, 1_767_311_999, 300),
        (1, 3, 2, 1_767_344_400, 700),
        (2, 3, 2, 1_767_348_000, 50),
    ]
    assert tree.listdir(("fs", "microsd", "log")) == [("D", "2026-01-01", 0), ("D", "2026-01-02", 0)]
    assert tree.listdir(("fs", "microsd", "log", "2026-01-02")) == [
        ("F", "09_00_00.ulg", 700),
        ("F", "10_00_00.ulg", 0),
        ("F", "10_00_00_1.ulg", 50),
    ]
    assert tree.real_file(("fs", "microsd", "log", "2026-01-01", "23_59_59.ulg")) == root / "2026-01-01/23_59_59.ulg"
    for parts in [("fs", "microsd", "log", "notes", "x.ulg"), ("fs", "microsd", "log", "2026-01-02", "readme.txt")]:
        with pytest.raises((NotInTree, PathRefused)):
            tree.real_file(parts)
    assert tree.erase_logs() == 3 and current.exists()  # the empty one too; never the one being written
    assert [e.path for e in tree.logs()] == [current]
