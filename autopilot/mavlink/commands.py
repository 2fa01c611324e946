"""Command dispatch: COMMAND_LONG, COMMAND_INT and SET_MODE, one function per MAV_CMD.

Each command function takes a :class:`CommandContext` (the message, its
seven params, the frame for COMMAND_INT, the link it came on, the node's
services) and returns a :class:`CommandOutcome`: the result, which becomes
the COMMAND_ACK (and a STATUSTEXT when it carries a reason), and an optional
message sent after the ACK (REQUEST_MESSAGE's answer).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from trisitl_foundation import px4_modes
from trisitl_foundation.geodesy import geodetic_to_ned
from trisitl_foundation.mavlink_io import mavlink
from trisitl_foundation.mavlink_protocol_version import MAVLINK_MSG_ID_PROTOCOL_VERSION

from autopilot.system.command_result import CommandResult, Result
from autopilot.commander.arming import FORCE_ARM_MAGIC
from autopilot.system.events import INFO, NOTICE, WARNING
from autopilot.flight_stack import FlightStack
from autopilot.mavlink.frames import altitude_amsl
from autopilot.mavlink import standard_modes
from autopilot.mavlink.gcs_links import GcsLinks, Peer
from autopilot.mavlink.telemetry import Streams, Telemetry
from autopilot.system.modes import Mode, mode_from_px4, px4_mode_name
from autopilot.navigator.orbit import OrbitRequest
from autopilot.system.params import ParamStore

MAV_RESULT = {
    Result.ACCEPTED: mavlink.MAV_RESULT_ACCEPTED,
    Result.TEMPORARILY_REJECTED: mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
    Result.DENIED: mavlink.MAV_RESULT_DENIED,
    Result.UNSUPPORTED: mavlink.MAV_RESULT_UNSUPPORTED,
    Result.FAILED: mavlink.MAV_RESULT_FAILED,
}
NOT_STREAMABLE = frozenset({"AUTOPILOT_VERSION", "PROTOCOL_VERSION"})  # sent on request only


@dataclass(frozen=True)
class NodeServices:
    """What commands may use of the node: the flight stack, the parameters, the message
    builders, each link's streams, and ``drain_events()`` (send what the stack queued now)."""

    stack: FlightStack
    params: ParamStore
    telemetry: Telemetry
    streams: dict[str, Streams]
    drain_events: Callable[[], None]


@dataclass(frozen=True)
class CommandContext:
    msg: object  # the COMMAND_LONG or COMMAND_INT
    p: tuple  # param1..param7 (COMMAND_INT: param1..param4, x, y, z)
    frame: int | None  # COMMAND_INT's frame; None for COMMAND_LONG
    link: str  # the link's name, "gcs" or "api"
    services: NodeServices

    @property
    def fc(self):
        return self.services.stack.commander

    @property
    def origin(self):
        return self.services.stack.estimator.origin


@dataclass(frozen=True)
class CommandOutcome:
    result: CommandResult
    reply: object = None  # a message, or a tuple of them, sent after the COMMAND_ACK


def _done(result: CommandResult) -> CommandOutcome:
    return CommandOutcome(result)


# ============================================================== the commands
def arm_disarm(c: CommandContext) -> CommandOutcome:
    p = c.p
    force = int(round(p[1])) == FORCE_ARM_MAGIC if math.isfinite(p[1]) else False
    if p[0] == 1.0:
        return _done(c.fc.arm(force))
    if p[0] == 0.0:
        return _done(c.fc.disarm(force))
    return _done(CommandResult(Result.DENIED, "Arm/disarm: param1 must be 0 or 1"))


def takeoff(c: CommandContext) -> CommandOutcome:
    alt = c.p[6]
    if c.frame is not None and math.isfinite(alt):
        alt = altitude_amsl(alt, c.frame, c.fc.home, c.origin)
        if alt is None:
            return _done(CommandResult(Result.UNSUPPORTED, f"Takeoff: frame {c.frame} not supported"))
    return _done(c.fc.nav_commands.takeoff(alt if math.isfinite(alt) else None))


def land(c: CommandContext) -> CommandOutcome:
    return _done(c.fc.nav_commands.land())


def return_to_launch(c: CommandContext) -> CommandOutcome:
    return _done(c.fc.set_mode(Mode.RTL))


def loiter_unlimited(c: CommandContext) -> CommandOutcome:
    return _done(c.fc.set_mode(Mode.HOLD))


def set_px4_mode(fc, main: int, sub: int) -> CommandResult:
    """DO_SET_MODE / SET_MODE. A mode that cannot be entered now (no estimate, no valid mission, ...)
    is TEMPORARILY_REJECTED whatever the reason, as PX4's commander answers every refused mode
    change (its user mode intention denied); a mode this vehicle does not have is UNSUPPORTED."""
    mode = mode_from_px4(main, sub)
    if mode is None:
        return CommandResult(Result.UNSUPPORTED, f"Mode {px4_mode_name(main, sub)} not supported")
    r = fc.set_mode(mode)
    return r if r.result is not Result.DENIED else CommandResult(Result.TEMPORARILY_REJECTED, r.reason)


def do_set_mode(c: CommandContext) -> CommandOutcome:
    p = c.p
    if not math.isfinite(p[0]) or not (int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
        return _done(CommandResult(Result.UNSUPPORTED, "Set mode: only PX4 custom modes are supported"))
    main = int(p[1]) if math.isfinite(p[1]) else 0
    sub = int(p[2]) if math.isfinite(p[2]) else 0
    return _done(set_px4_mode(c.fc, main, sub))


NOT_GIVEN_DEGE7 = (0, 0x7FFFFFFF, -0x80000000)  # 0, INT32_MAX, and INT32_MIN (MAVSDK's cast of a NaN)


def _degE7(v: float) -> float:
    return v * 1e-7 if v not in NOT_GIVEN_DEGE7 else math.nan


def reposition(c: CommandContext) -> CommandOutcome:
    p, fc, origin = c.p, c.fc, c.origin
    speed = p[0] if math.isfinite(p[0]) and p[0] > 0 else None
    yaw = p[3] if math.isfinite(p[3]) else None
    lat, lon, alt = p[4], p[5], p[6]
    if c.frame is not None:  # COMMAND_INT: degE7 integers, altitude in the frame
        lat, lon = _degE7(lat), _degE7(lon)
        if math.isfinite(alt):
            alt = altitude_amsl(alt, c.frame, fc.home, origin)
            if alt is None:
                return _done(CommandResult(Result.UNSUPPORTED, f"Reposition: frame {c.frame} not supported"))
    else:
        alt = altitude_amsl(alt, mavlink.MAV_FRAME_GLOBAL, fc.home, origin) if math.isfinite(alt) else math.nan
    e = fc.estimate
    if e is None or origin is None:
        return _done(CommandResult(Result.TEMPORARILY_REJECTED, "Reposition denied: no position estimate"))
    if not (math.isfinite(lat) and math.isfinite(lon)):
        lat, lon = e.lat, e.lon
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        return _done(CommandResult(Result.DENIED, "Reposition denied: latitude/longitude out of range"))
    if alt is None or not math.isfinite(alt):
        alt = e.alt
    target = geodetic_to_ned(origin, lat, lon, alt)
    return _done(fc.nav_commands.reposition(target, yaw, speed))


def orbit(c: CommandContext) -> CommandOutcome:
    """DO_ORBIT: param1 radius (signed), param2 velocity, param3 ORBIT_YAW_BEHAVIOUR, 5/6/7 the centre;
    NaN keeps the orbit's value (or the default, or here when not orbiting)."""
    p, fc, origin = c.p, c.fc, c.origin
    lat, lon, alt = p[4], p[5], p[6]
    if c.frame is not None:  # COMMAND_INT: degE7 integers
        lat, lon = _degE7(lat), _degE7(lon)
    if math.isinf(lat) or math.isinf(lon) or math.isinf(alt):
        return _done(CommandResult(Result.DENIED, "Orbit denied: centre not finite"))
    if origin is None:
        return _done(CommandResult(Result.TEMPORARILY_REJECTED, "Orbit denied: no position estimate"))
    if math.isfinite(lat) != math.isfinite(lon):
        return _done(CommandResult(Result.DENIED, "Orbit denied: latitude and longitude must both be given"))
    if math.isfinite(lat) and not (-90 <= lat <= 90 and -180 <= lon <= 180):
        return _done(CommandResult(Result.DENIED, "Orbit denied: latitude/longitude out of range"))
    # param7 / z is metres AMSL whatever the frame, as PX4's FlightTaskOrbit takes it (MAVSDK's
    # do_orbit sends its absolute_altitude_m in a COMMAND_INT of frame GLOBAL_RELATIVE_ALT)
    amsl = alt if math.isfinite(alt) else origin[2]
    e = fc.estimate
    here = (e.lat, e.lon) if e is not None else origin[:2]
    n, east, d = geodetic_to_ned(
        origin, lat if math.isfinite(lat) else here[0], lon if math.isfinite(lon) else here[1], amsl
    )
    centre = (n, east) if math.isfinite(lat) else None
    z = d if math.isfinite(alt) else None

    def given(v):
        return None if math.isnan(v) else v

    yaw = None if not math.isfinite(p[2]) else int(round(p[2]))
    return _done(fc.nav_commands.orbit(OrbitRequest(given(p[0]), given(p[1]), yaw, centre, z)))


def change_speed(c: CommandContext) -> CommandOutcome:
    return _done(c.fc.nav_commands.change_speed(c.p[1]))


def set_message_interval(c: CommandContext) -> CommandOutcome:
    p = c.p
    msg_id = int(p[0]) if math.isfinite(p[0]) else -1
    name = c.services.telemetry.ids.get(msg_id)
    if name is None or name in NOT_STREAMABLE:
        return _done(CommandResult(Result.UNSUPPORTED, f"Message {msg_id} cannot be streamed"))
    interval = p[1]
    if not math.isfinite(interval) or (interval < 0 and interval != -1):
        return _done(CommandResult(Result.DENIED, "Message interval must be -1, 0 or > 0 us"))
    if 0 < interval < 1000:
        return _done(CommandResult(Result.DENIED, "Message interval below 1000 us"))
    c.services.streams[c.link].set_interval(name, interval)
    return _done(CommandResult(Result.ACCEPTED))


def get_message_interval(c: CommandContext) -> CommandOutcome:
    """The ACK, then MESSAGE_INTERVAL: the interval on this link (us), -1 not streamed, 0 not available here."""
    msg_id = int(c.p[0]) if math.isfinite(c.p[0]) and 0 <= c.p[0] <= 0xFFFF else -1  # MESSAGE_INTERVAL's uint16
    if msg_id < 0:
        return _done(CommandResult(Result.DENIED, "Get message interval: bad message id"))
    name = c.services.telemetry.ids.get(msg_id)
    if name is None or name in NOT_STREAMABLE:
        interval = 0
    else:
        seconds = c.services.streams[c.link].interval.get(name)
        interval = -1 if seconds is None else int(round(seconds * 1e6))
    return CommandOutcome(CommandResult(Result.ACCEPTED), mavlink.MAVLink_message_interval_message(msg_id, interval))


def _send_message(c: CommandContext, msg_id: int) -> CommandOutcome:
    """The ACK, then the message itself (REQUEST_MESSAGE and the older requests for one message). A message
    this vehicle does not serve (COMPONENT_METADATA, CAMERA_INFORMATION, GIMBAL_MANAGER_INFORMATION, ... that
    QGroundControl asks for at every connect) is UNSUPPORTED, without a STATUSTEXT; a param1 that cannot be a
    message id (negative, not finite, beyond 24 bits) is DENIED."""
    if not 0 <= msg_id < 1 << 24:
        return _done(CommandResult(Result.DENIED, f"Request message: {msg_id} is not a message id"))
    telemetry = c.services.telemetry
    name = telemetry.ids.get(msg_id)
    if name is None:
        return _done(CommandResult(Result.UNSUPPORTED))
    out = telemetry.builders[name]()
    if out is None:  # e.g. HOME_POSITION before the first fix: MAVSDK asks every 2 s, no text needed
        return _done(CommandResult(Result.TEMPORARILY_REJECTED))
    return CommandOutcome(CommandResult(Result.ACCEPTED), out)


def request_message(c: CommandContext) -> CommandOutcome:
    msg_id = int(c.p[0]) if math.isfinite(c.p[0]) else -1
    if msg_id == standard_modes.MSG_ID_AVAILABLE_MODES:  # param2: the mode's index from 1, 0 for all
        index = int(c.p[1]) if math.isfinite(c.p[1]) else -1
        modes = standard_modes.available_modes(index)
        if modes is None:
            return _done(CommandResult(Result.DENIED, f"Available modes: no mode {index}"))
        return CommandOutcome(CommandResult(Result.ACCEPTED), modes)
    return _send_message(c, msg_id)


def set_standard_mode(c: CommandContext) -> CommandOutcome:
    std = int(c.p[0]) if math.isfinite(c.p[0]) else -1
    return _done(standard_modes.set_standard_mode(c.fc, std))


def request_capabilities(c: CommandContext) -> CommandOutcome:
    return _send_message(c, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)


def request_protocol_version(c: CommandContext) -> CommandOutcome:
    return _send_message(c, MAVLINK_MSG_ID_PROTOCOL_VERSION)


def set_actuator(c: CommandContext) -> CommandOutcome:
    """DO_SET_ACTUATOR: param1..6 the values (-1..1) of Peripheral via Actuator Set 1..6, param7 the set's index.
    As PX4: the command is ACCEPTED (its commander answers so unconditionally); index 0 sets all six values
    (a NaN one puts its output at the disarmed value), another index changes nothing; the outputs configured
    as a peripheral (PWM_MAIN_FUNCn 301..306) follow while armed. The rotors and the tail servo never do
    (autopilot/control/outputs.py). COMMAND_INT: param5 and param6 are x and y * 1e-7 (both INT32_MAX: NaN), as PX4's
    mavlink_receiver turns every COMMAND_INT's x and y into a vehicle command's."""
    p = c.p
    if c.frame is not None:
        ignore = p[4] == 0x7FFFFFFF and p[5] == 0x7FFFFFFF
        p = p[:4] + ((math.nan, math.nan) if ignore else (p[4] * 1e-7, p[5] * 1e-7)) + p[6:]
    c.services.stack.actuator_set.command(p)
    return _done(CommandResult(Result.ACCEPTED))


def get_home_position(c: CommandContext) -> CommandOutcome:
    return _send_message(c, mavlink.MAVLINK_MSG_ID_HOME_POSITION)


def mission_start(c: CommandContext) -> CommandOutcome:
    p0 = c.p[0]
    first = int(p0) if math.isfinite(p0) and p0 > 0 else None
    if first is not None:
        r = c.fc.plans.set_mission_current(first)
        if not r.ok:
            return _done(r)
    return _done(c.fc.set_mode(Mode.MISSION))


def set_mission_current(c: CommandContext) -> CommandOutcome:
    p0 = c.p[0]
    if not math.isfinite(p0) or p0 < 0:
        return _done(CommandResult(Result.DENIED, "Set mission current: bad item number"))
    return _done(c.fc.plans.set_mission_current(int(p0)))


def inject_failure(c: CommandContext) -> CommandOutcome:
    s = c.services
    r = s.stack.failures.command(s.params.get_int("SYS_FAILURE_EN") == 1, c.p[0], c.p[1], c.p[2])
    result = Result(r.result)  # the same three words
    if result is Result.ACCEPTED:
        c.fc.say(WARNING, r.text)  # every link hears it (before the ACK), and the log keeps it
        s.drain_events()
        return _done(CommandResult(result))
    return _done(CommandResult(result, r.text))


def flight_termination(c: CommandContext) -> CommandOutcome:
    """param1 > 0.5 terminates (motors off, the vehicle falls); below, nothing to end (PX4 acks it)."""
    p0 = c.p[0]
    if not math.isfinite(p0):
        return _done(CommandResult(Result.DENIED, "Flight termination: param1 must be a number"))
    if p0 <= 0.5:
        return _done(CommandResult(Result.ACCEPTED))
    r = c.fc.terminate()
    c.services.drain_events()  # the reason on every link (and in the log) before the ACK
    return _done(r)


COMMANDS: dict[int, Callable[[CommandContext], CommandOutcome]] = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: arm_disarm,
    mavlink.MAV_CMD_NAV_TAKEOFF: takeoff,
    mavlink.MAV_CMD_NAV_LAND: land,
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: return_to_launch,
    mavlink.MAV_CMD_NAV_LOITER_UNLIM: loiter_unlimited,
    mavlink.MAV_CMD_DO_SET_MODE: do_set_mode,
    mavlink.MAV_CMD_DO_SET_STANDARD_MODE: set_standard_mode,
    mavlink.MAV_CMD_DO_REPOSITION: reposition,
    mavlink.MAV_CMD_DO_CHANGE_SPEED: change_speed,
    mavlink.MAV_CMD_DO_ORBIT: orbit,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: set_message_interval,
    mavlink.MAV_CMD_REQUEST_MESSAGE: request_message,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: request_capabilities,
    mavlink.MAV_CMD_GET_HOME_POSITION: get_home_position,
    mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: get_message_interval,
    mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION: request_protocol_version,
    mavlink.MAV_CMD_DO_SET_ACTUATOR: set_actuator,
    mavlink.MAV_CMD_MISSION_START: mission_start,
    mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: set_mission_current,
    mavlink.MAV_CMD_INJECT_FAILURE: inject_failure,
    mavlink.MAV_CMD_DO_FLIGHTTERMINATION: flight_termination,
}


def run_command(command: int, c: CommandContext) -> CommandOutcome:
    fn = COMMANDS.get(command)
    if fn is None:
        return _done(CommandResult(Result.UNSUPPORTED, f"Command {command} not supported"))
    return fn(c)


# ============================================================ the messages
class CommandHandlers:
    """COMMAND_LONG, COMMAND_INT and SET_MODE off the links, answered with COMMAND_ACK."""

    def __init__(self, services: NodeServices, links: GcsLinks):
        self.services = services
        self.links = links

    def register(self) -> None:
        self.links.route("COMMAND_LONG", self.on_command_long)
        self.links.route("COMMAND_INT", self.on_command_int)
        self.links.route("SET_MODE", self.on_set_mode, addressed=False)  # addressed to the system only

    def on_command_long(self, msg, peer: Peer) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._run(msg, peer, p, None)

    def on_command_int(self, msg, peer: Peer) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
        self._run(msg, peer, p, msg.frame)

    def _run(self, msg, peer: Peer, p: tuple, frame: int | None) -> None:
        outcome = run_command(msg.command, CommandContext(msg, p, frame, peer.name, self.services))
        self.ack(peer, msg, msg.command, outcome.result)
        reply = outcome.reply
        if reply is not None:  # REQUEST_MESSAGE: the ACK, then the message(s)
            for m in reply if isinstance(reply, tuple) else (reply,):
                self.links.reply(peer, m)

    def on_set_mode(self, msg, peer: Peer) -> None:
        if msg.target_system not in (0, self.links.system_id):
            return
        if not msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result = CommandResult(Result.UNSUPPORTED, "Set mode: only PX4 custom modes are supported")
        else:
            result = set_px4_mode(self.services.stack.commander, *px4_modes.decode(msg.custom_mode))
        self.ack(peer, msg, mavlink.MAVLINK_MSG_ID_SET_MODE, result)

    def ack(self, peer: Peer, msg, command: int, result: CommandResult) -> None:
        if result.reason:
            sev = INFO if result.ok else (NOTICE if result.result is Result.UNSUPPORTED else WARNING)
            self.links.say_to(peer, sev, result.reason)
        self.links.reply(
            peer,
            mavlink.MAVLink_command_ack_message(
                command, MAV_RESULT[result.result], 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            ),
        )
