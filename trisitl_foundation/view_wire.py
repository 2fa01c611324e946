"""The viewer's truth datagram: what a plant tells a 3-D viewer (``trisitl view``, docs/view.md) about itself.

Every plant sends one UDP datagram to 127.0.0.1:(:data:`TRUTH_PORT_BASE` + instance) (``--truth-port PORT``
elsewhere, 0 never) at a fixed wall-clock rate (:data:`VIEW_RATE_HZ`) whatever the simulation speed: one
non-blocking ``sendto`` of about 400 bytes, dropped by the kernel when nobody listens, so a viewer started
at any time (``trisitl view``) finds the truth of every running vehicle on its instance's port. The payload
is JSON (one object, the keys of :func:`encode`): the viewer forwards it to its pages as it is, and at 30
datagrams a second its format costs nothing that matters; the plant's loop only reads the clock once a step.

Frames as everywhere (docs/flight-model.md): position and velocity NED in metres from the plant's
origin, the quaternion Hamilton ``(w, x, y, z)`` body FRD -> NED, rotor speeds in rpm, the tail
servo angle in radians.
"""

from __future__ import annotations

import json
import math
import socket
import time

VIEW_RATE_HZ = 30.0  # truth datagrams a wall second
VIEW_HOST = "127.0.0.1"
TRUTH_PORT_BASE = 19570  # + instance: where a plant's truth datagrams go (beside PX4's 18570 + instance GCS ports)


def truth_port(instance: int) -> int:
    """The UDP port instance ``instance``'s plant sends its truth to."""
    return TRUTH_PORT_BASE + instance


def geometry_of(airframe) -> dict:
    """The arms of an :class:`~trisitl_foundation.airframe.Airframe` as the viewer draws them: rotor 1 (the tail,
    tilting about body x) at (l1, 0, 0), rotors 2 and 3 at (-l2, +-l3, 0), the servo's limit and the top speed."""
    return {
        "l1": airframe.l1,
        "l2": airframe.l2,
        "l3": airframe.l3,
        "servo_max": airframe.actuators.servo_angle_max,
        "rpm_max": airframe.actuators.rotor_speed_max,
        "name": airframe.name,
    }


def encode(
    system_id: int,
    instance: int,
    sim_time: float,
    step: int,
    speed: float,
    position,
    velocity,
    quaternion,
    rotor_speeds,
    servo_angle: float,
    on_ground: bool,
    geometry: dict,
    battery: tuple[float, float] | None,
    home: tuple[float, float, float],
    time_usec: int | None = None,
) -> bytes:
    """One datagram. ``speed``: the plant's pacing (inf: max, sent as 0); ``geometry``: the airframe's
    arms (``l1``, ``l2``, ``l3`` m, ``servo_max`` rad, ``rpm_max``); ``battery``: (volts, state of charge 0..1) or
    None; ``home``: the plant's origin (lat deg, lon deg, alt m); ``time_usec``: the HIL time of the state (the
    ``time_usec`` of its HIL_SENSOR: the autopilot's clock, which starts a second after ``sim_time``'s 0), sent as
    ``usec`` when given."""
    obj = {
        "sysid": system_id,
        "instance": instance,
        "t": round(sim_time, 6),
        "step": step,
        "wall": round(time.time(), 4),
        "speed": 0.0 if speed == float("inf") else speed,
        "x": [round(v, 4) for v in position],
        "v": [round(v, 3) for v in velocity],
        "q": [round(v, 6) for v in quaternion],
        "rpm": [round(v, 1) for v in rotor_speeds],
        "tail": round(servo_angle, 5),
        "ground": bool(on_ground),
        "geom": geometry,
        "battery": None if battery is None else [round(battery[0], 3), round(battery[1], 4)],
        "home": list(home),
    }
    if time_usec is not None:
        obj["usec"] = int(time_usec)
    return json.dumps(obj, separators=(",", ":")).encode()


# what a truth datagram holds (encode's keys): a number, an integer, n finite numbers, ...
_NUMBER, _INTEGER = "number", "integer"
SCHEMA: dict[str, str | int] = {
    "sysid": _INTEGER,
    "instance": _INTEGER,
    "t": _NUMBER,
    "step": _INTEGER,
    "wall": _NUMBER,
    "speed": _NUMBER,
    "x": 3,
    "v": 3,
    "q": 4,
    "rpm": 3,
    "tail": _NUMBER,
    "home": 3,
}
GEOMETRY_KEYS = ("l1", "l2", "l3", "servo_max", "rpm_max")


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _numbers(v, n: int) -> bool:
    return isinstance(v, list) and len(v) == n and all(_number(c) for c in v)


def _valid(obj) -> bool:
    """``obj`` is what :func:`encode` makes: every key of SCHEMA of its kind, the geometry's numbers, the
    battery None or two numbers, ``ground`` a bool, ``usec`` (when given) an integer."""
    if not isinstance(obj, dict):
        return False
    for key, kind in SCHEMA.items():
        v = obj.get(key)
        if kind == _INTEGER:
            ok = isinstance(v, int) and not isinstance(v, bool)
        elif kind == _NUMBER:
            ok = _number(v)
        else:
            ok = isinstance(kind, int) and _numbers(v, kind)
        if not ok:
            return False
    geom, battery = obj.get("geom"), obj.get("battery", ())
    return (
        0 < obj["sysid"] < 256
        and isinstance(obj.get("ground"), bool)
        and isinstance(geom, dict)
        and all(_number(geom.get(k)) for k in GEOMETRY_KEYS)
        and isinstance(geom.get("name", ""), str)
        and (battery is None or _numbers(battery, 2))
        and (obj.get("usec") is None or (isinstance(obj["usec"], int) and not isinstance(obj["usec"], bool)))
    )


def decode(data: bytes) -> dict | None:
    """The datagram's object, or None when it is not a truth datagram (:func:`encode`'s keys, each of its
    kind, every number finite): anything else on the port is ignored."""
    try:
        obj = json.loads(data)
    except (ValueError, UnicodeDecodeError, RecursionError):
        return None
    return obj if _valid(obj) else None


class ViewPublisher:
    """The plant's side: ``due(now)`` says whether a datagram is due at wall time ``now`` (monotonic);
    ``send(payload)`` sends it without ever blocking or raising (nobody listening is the normal case)."""

    def __init__(self, port: int, rate_hz: float = VIEW_RATE_HZ, host: str = VIEW_HOST):
        if not 0 < port < 65536:
            raise ValueError(f"view port must be 1..65535, got {port}")
        self.address = (host, port)
        self.period = 1.0 / rate_hz
        self.next_due = 0.0
        self.sent = 0
        self.dropped = 0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)

    def due(self, now: float) -> bool:
        if now < self.next_due:
            return False
        # fixed rate on the wall clock; after a gap (a stalled machine) the next one a period from now, not at
        # once (no burst to catch up)
        nxt = self.next_due + self.period
        self.next_due = nxt if nxt > now else now + self.period
        return True

    def send(self, payload: bytes) -> None:
        try:
            self.sock.sendto(payload, self.address)
            self.sent += 1
        except OSError:  # ECONNREFUSED from an earlier datagram nobody took, a full buffer: drop it
            self.dropped += 1

    def close(self) -> None:
        self.sock.close()
