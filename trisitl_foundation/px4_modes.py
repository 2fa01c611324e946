"""PX4's flight-mode numbers, defined once for the whole repository.

PX4 packs its mode into HEARTBEAT.custom_mode (and SET_MODE, DO_SET_MODE) as
``main << 16 | sub << 24``. Main modes: MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4,
ACRO 5, OFFBOARD 6, STABILIZED 7. AUTO's sub modes: READY 1, TAKEOFF 2,
LOITER 3, MISSION 4, RTL 5, LAND 6, RTGS 7, FOLLOW_TARGET 8, PRECLAND 9.
POSCTL's sub modes: POSCTL 0, ORBIT 1 (PX4's Orbit mode, MAV_CMD_DO_ORBIT).
Ground stations decode only this encoding, so the vehicle and the ground
station scripts both use it.
"""

from __future__ import annotations

MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6, "STABILIZED": 7}
AUTO_SUB = {
    "READY": 1,
    "TAKEOFF": 2,
    "LOITER": 3,
    "MISSION": 4,
    "RTL": 5,
    "LAND": 6,
    "RTGS": 7,
    "FOLLOW_TARGET": 8,
    "PRECLAND": 9,
}
POSCTL_SUB = {"ORBIT": 1}
SUB_MODES = {MAIN["AUTO"]: AUTO_SUB, MAIN["POSCTL"]: POSCTL_SUB}  # the main modes that have sub modes

# (main, sub) of every named mode; sub is 0 outside AUTO and POSCTL
MODES: dict[str, tuple[int, int]] = {name: (number, 0) for name, number in MAIN.items() if name != "AUTO"}
MODES.update({f"AUTO_{name}": (MAIN["AUTO"], number) for name, number in AUTO_SUB.items()})
MODES.update({f"POSCTL_{name}": (MAIN["POSCTL"], number) for name, number in POSCTL_SUB.items()})
# the short names MAVSDK, MAVProxy and QGroundControl show
ALIASES = {
    "HOLD": "AUTO_LOITER",
    "LOITER": "AUTO_LOITER",
    "TAKEOFF": "AUTO_TAKEOFF",
    "LAND": "AUTO_LAND",
    "RTL": "AUTO_RTL",
    "RETURN": "AUTO_RTL",
    "MISSION": "AUTO_MISSION",
    "POSITION": "POSCTL",
    "ALTITUDE": "ALTCTL",
    "ORBIT": "POSCTL_ORBIT",
    "FOLLOW_ME": "AUTO_FOLLOW_TARGET",
    "FOLLOW": "AUTO_FOLLOW_TARGET",
}


def encode(main: int, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode of (main, sub)."""
    return (main << 16) | (sub << 24)


def decode(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a HEARTBEAT.custom_mode; sub is 0 for a main mode without sub modes."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    return main, (sub if main in SUB_MODES else 0)


def custom_mode(name: str) -> int:
    """HEARTBEAT.custom_mode of a mode name (``AUTO_LOITER``, or an alias such as ``HOLD``)."""
    key = name.upper()
    return encode(*MODES[ALIASES.get(key, key)])


_NAMES = {v: k for k, v in MODES.items()}


def name(custom_mode_value: int) -> str:
    """The PX4 name of a HEARTBEAT.custom_mode (``AUTO_LOITER``), or ``main M sub S``."""
    main, sub = decode(custom_mode_value)
    return _NAMES.get((main, sub), f"main {main} sub {sub}")
