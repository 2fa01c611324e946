"""The wire's ping-pong limit: two processes that only exchange HIL_SENSOR and HIL_ACTUATOR_CONTROLS.

    python3 -m trisitl.bench.wire_pingpong [--round-trips 20000]

The reference for the lockstep figures, as RotorPy is for the control step and the plant: this
process and a forked echo on loopback UDP, each reading a raw non-blocking socket polled in a loop
(what a lockstep pair alone on the machine does at ``--speed max``), with pymavlink packing and
parsing every message (MAVLink 2, ``MAVLink.parse_buffer``: plain pymavlink, none of trisitl's own
wire code). This side packs a HIL_SENSOR, sends it and waits for the answer; the echo parses it,
packs a HIL_ACTUATOR_CONTROLS of the same ``time_usec`` and sends it back. No physics and no control:
``wire_ceiling_factor`` (4 ms, one 250 Hz step, over the median round trip) is the most a lockstep
pair could reach on this machine with nothing but the wire to do.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import socket
import sys
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

STEP_S = 0.004  # the default preset's 250 Hz step
WAIT_S = 2.0  # a round trip longer than this is a failure, not a figure


def _recv(sock: socket.socket, deadline_s: float = WAIT_S) -> bytes:
    """Poll ``sock`` (non-blocking) until a datagram comes."""
    t_end = time.monotonic() + deadline_s
    while True:
        try:
            return sock.recv(2048)
        except BlockingIOError:
            if time.monotonic() > t_end:
                raise TimeoutError(f"no datagram within {deadline_s} s") from None


def _echo(sock: socket.socket, peer, count: int) -> None:
    mav = mavlink.MAVLink(None, 1, 1)
    controls = [0.0] * 16
    for _ in range(count):
        for msg in mav.parse_buffer(_recv(sock)) or ():
            if msg.get_type() == "HIL_SENSOR":
                sock.sendto(mav.hil_actuator_controls_encode(msg.time_usec, controls, 0, 0).pack(mav), peer)


def measure(round_trips: int = 20000, warmup: int = 500) -> dict:
    """Median and p99 of ``round_trips`` timed round trips (after ``warmup`` untimed ones)."""
    total = round_trips + warmup
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for s in (a, b):
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
    child = mp.get_context("fork").Process(target=_echo, args=(b, a.getsockname(), total), daemon=True)
    child.start()
    try:
        mav = mavlink.MAVLink(None, 1, 51)
        peer, pc = b.getsockname(), time.perf_counter_ns
        ns = []
        for i in range(total):
            t0 = pc()
            a.sendto(
                mav.hil_sensor_encode(
                    i * 4000, 0.1, -0.2, -9.81, 0.01, 0.02, 0.03, 0.2, 0.01, 0.4, 1013.25, 0.0, 12.0, 20.0, 0x1FFF
                ).pack(mav),
                peer,
            )
            while not any(
                m.get_type() == "HIL_ACTUATOR_CONTROLS" and m.time_usec == i * 4000
                for m in mav.parse_buffer(_recv(a)) or ()
            ):
                pass
            if i >= warmup:
                ns.append(pc() - t0)
    finally:
        child.join(timeout=5.0)
        if child.is_alive():
            child.kill()
        a.close()
        b.close()
    ns.sort()
    p50 = ns[len(ns) // 2] / 1e3
    return {
        "wire_round_trip_us": p50,
        "wire_ceiling_factor": STEP_S * 1e6 / p50,
        "details": {
            "wire_pingpong": {
                "round_trips": len(ns),
                "p50_us": p50,
                "p99_us": ns[min(len(ns) - 1, int(0.99 * len(ns)))] / 1e3,
                "messages": "HIL_SENSOR -> HIL_ACTUATOR_CONTROLS, MAVLink 2",
                "read": "raw non-blocking sockets polled, MAVLink.parse_buffer",
            }
        },
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--round-trips", type=int, default=20000)
    args = ap.parse_args(argv)
    print(json.dumps(measure(args.round_trips), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
