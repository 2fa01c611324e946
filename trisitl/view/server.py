"""The viewer process: one HTTP + WebSocket port on 127.0.0.1 (``websockets``), the page and its state.

- ``GET /`` and ``/static/...``: the page (``trisitl/view/static``: index.html, view.js and the vendored
  three.js build); nothing is fetched from the network.
- ``/ws``: the :class:`~trisitl.view.state.Fleet` snapshot as JSON, at once on connecting (a late page gets
  the current state) and then :data:`PAGE_RATE_HZ` times a wall second. A page whose socket is backed up
  is skipped (no queue grows for a slow or hung page); a page may send ``{"replay": ...}`` commands.
- UDP ``19570 + instance`` for each instance watched: its plant's truth datagrams
  (:mod:`trisitl_foundation.view_wire`).
- :class:`~trisitl.view.mavlink_tap.VehicleTap` per live vehicle: what its autopilot knows, over its view
  link.

The sockets of both are drained at each push, not watched by the event loop: the viewer wakes
:data:`PAGE_RATE_HZ` times a wall second while a page is open (:data:`IDLE_RATE_HZ` while none is),
whatever arrives in between. The pair never waits for any of this: the plant sends its datagrams and
forgets them, and the autopilot streams to us what we ask for, on a link of our own.
"""

from __future__ import annotations

import asyncio
import json
import math
import mimetypes
import socket
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from trisitl_foundation.view_wire import VIEW_HOST, decode, truth_port

from trisitl.view.state import Fleet

if TYPE_CHECKING:
    from trisitl.view.mavlink_tap import VehicleTap

STATIC = Path(__file__).parent / "static"
PAGE_RATE_HZ = 30.0
IDLE_RATE_HZ = 10.0  # with no page open (nor a replay): the sources read this many times a wall second
BACKLOG_BYTES = 256 * 1024  # a page with this much unsent is skipped until it has read it
DEFAULT_HTTP_PORT = 8470  # the first port tried; the next free one above it when taken (another fleet's view),
# then one the kernel picks
PORT_TRIES = 30


def _finite(obj):
    """``obj`` with every NaN and infinity as None (null: what JSON.parse accepts)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


class TruthPort:
    """A plant's truth port: a non-blocking UDP socket on ``VIEW_HOST:port`` (OSError when it is taken)."""

    def __init__(self, port: int):
        self.port = port
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((VIEW_HOST, port))
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)

    def drain(self, fleet: Fleet, limit: int = 1000) -> int:
        """Every truth datagram the kernel holds for us into ``fleet``: how many were truths."""
        n = 0
        recv = self.sock.recv
        for _ in range(limit):
            try:
                data = recv(65535)
            except BlockingIOError:
                break
            except OSError:
                continue
            truth = decode(data)
            if truth is not None:
                n += 1
                fleet.on_truth(truth)
        return n

    def close(self) -> None:
        self.sock.close()


class ViewServer:
    """Serves the page for ``fleet``: live, the vehicles of ``instances`` (their truth ports and a
    ground-station tap each); or a replay's ``player`` (:class:`trisitl.view.replay.Player`), advanced on
    the wall clock and steered by the page."""

    def __init__(
        self,
        fleet: Fleet | None = None,
        http_port: int | None = None,
        instances: tuple[int, ...] = (),
        player=None,
        out=None,
    ):
        self.fleet = fleet or Fleet()
        self.http_port = http_port
        self.instances = tuple(instances)
        self.truth_ports: list[TruthPort] = []
        self.player = player
        self.out = out or sys.stdout
        self.pages: set = set()
        self.taps: dict[int, VehicleTap] = {}
        self.sent = 0
        self.skipped = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self.truth_received = 0

    # ----------------------------------------------------------------- HTTP
    def _http(self, connection, request):
        path = request.path.split("?", 1)[0]
        if path == "/ws":
            return None  # the WebSocket handshake
        if path in ("/", "/index.html"):
            path = "/static/index.html"
        if not path.startswith("/static/"):
            return connection.respond(404, "not found\n")
        target = (STATIC / path[len("/static/") :]).resolve()
        if STATIC.resolve() not in target.parents or not target.is_file():
            return connection.respond(404, "not found\n")
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        body = target.read_bytes()
        kind = "text/javascript" if target.suffix == ".js" else (mimetypes.guess_type(target.name)[0] or "text/plain")
        return Response(
            200,
            "OK",
            Headers([("Content-Type", kind), ("Content-Length", str(len(body))), ("Cache-Control", "no-cache")]),
            body,
        )

    # ------------------------------------------------------------ WebSocket
    async def _page(self, ws) -> None:
        self.pages.add(ws)
        try:
            self._read(time.monotonic())  # read up to now: the loop may be in a wait of IDLE_RATE_HZ's
            await ws.send(self._frame())  # a page that connects late gets the current state at once
            async for text in ws:
                self._command(text)
        except Exception:  # a page that goes away mid-frame: it is only forgotten
            pass
        finally:
            self.pages.discard(ws)

    def _command(self, text) -> None:
        try:
            cmd = json.loads(text)
        except ValueError:
            return
        if self.player is not None and isinstance(cmd, dict) and "replay" in cmd:
            self.player.command(cmd["replay"])

    def _frame(self) -> str:
        text = json.dumps(self.fleet.snapshot(), separators=(",", ":"))
        if "NaN" in text or "Infinity" in text:  # not JSON to a browser (a log's NaN setpoint, a NaN param)
            text = json.dumps(_finite(self.fleet.snapshot()), separators=(",", ":"))
        return text

    def _read(self, now: float) -> None:
        """The sources up to ``now``: the replay advanced, or what the truth ports and the taps hold."""
        if self.player is not None:
            self.player.advance(now)
        for port in self.truth_ports:
            self.truth_received += port.drain(self.fleet)
        for tap in self.taps.values():
            tap.tick(now)

    async def _push(self) -> None:
        from websockets.asyncio.server import broadcast

        nxt = time.monotonic()
        while True:
            self._read(time.monotonic())
            if self.pages:
                ready = [
                    p
                    for p in self.pages
                    if p.transport is not None and p.transport.get_write_buffer_size() < BACKLOG_BYTES
                ]
                self.skipped += len(self.pages) - len(ready)
                if ready:
                    broadcast(ready, self._frame())
                    self.sent += len(ready)
            nxt += 1.0 / (PAGE_RATE_HZ if self.pages or self.player is not None else IDLE_RATE_HZ)
            await asyncio.sleep(max(0.0, nxt - time.monotonic()))
            if time.monotonic() - nxt > 1.0:  # far behind (a stalled machine): do not burst
                nxt = time.monotonic()

    # ------------------------------------------------------------ taps
    def listen_truth(self, port: int) -> None:
        """Take the plant's truth datagrams on ``port`` (OSError when it is taken); call it in the loop's thread."""
        self.truth_ports.append(TruthPort(port))

    async def _attach(self, instance: int) -> None:
        """The truth port and the ground-station tap of one instance (system id instance + 1)."""
        from trisitl.view.mavlink_tap import VehicleTap

        port = truth_port(instance)
        try:
            self.listen_truth(port)
        except OSError as exc:  # another viewer has it: this one draws the vehicle from its estimate
            print(
                f"view: truth port {port} of instance {instance}: {exc.strerror}; drawing its estimate",
                file=self.out,
                flush=True,
            )
        self.taps[instance + 1] = VehicleTap(self.fleet.vehicle(instance + 1), instance, VIEW_HOST)

    # ------------------------------------------------------------ run
    async def serve(self, ready=None) -> None:
        from websockets.asyncio.server import serve

        self._loop = asyncio.get_running_loop()
        try:
            for n in self.instances:
                await self._attach(n)
            await self._serve_http(serve, ready)
        finally:
            for port in self.truth_ports:
                port.close()
            for tap in self.taps.values():
                tap.close()

    async def _serve_http(self, serve, ready) -> None:
        ports = (
            [self.http_port]
            if self.http_port is not None
            else [*range(DEFAULT_HTTP_PORT, DEFAULT_HTTP_PORT + PORT_TRIES), 0]
        )
        server = None
        for port in ports:  # the first free one: several fleets' views on one machine do not collide
            try:
                server = await serve(
                    self._page, VIEW_HOST, port, process_request=self._http, max_size=2**16, compression=None
                )
                break
            except OSError:
                if port is ports[-1]:
                    raise
        assert server is not None  # the last port (0, any) either binds or raises
        async with server:
            self.http_port = server.sockets[0].getsockname()[1]
            print(f"view: http://{VIEW_HOST}:{self.http_port}/", file=self.out, flush=True)
            if ready is not None:
                ready(self)
            await self._push()

    def run(self) -> int:
        try:
            asyncio.run(self.serve())
        except KeyboardInterrupt:
            pass
        return 0
