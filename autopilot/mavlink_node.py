"""The autopilot process: the MAVLink shell around the pure flight controller.

Links (all UDP on loopback unless ``--bind`` says otherwise):

- plant: sends to ``4560 + instance``; HEARTBEATs once a second until the
  plant's first HIL_SENSOR, then answers every HIL_SENSOR with
  HIL_ACTUATOR_CONTROLS (lockstep flag set, zeros while disarmed) before
  doing anything else.
- GCS: local ``18570 + instance``, sends to ``14550 + instance``
  (QGroundControl, MAVProxy); API: local ``14580 + instance``, sends to
  ``14540 + instance`` (MAVSDK). Both answer whoever talks to them.

One handler per incoming message type; telemetry streams run on the
plant's clock. A flight log (.tlog) records what crosses the wire plus the
controller's internals.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import time
from pathlib import Path

from trisitl.foundation.airframe import Airframe
from trisitl.foundation.geodesy import geodetic_to_ned
from trisitl.foundation.hil import (
    AUTOPILOT_COMPONENT_ID,
    HIL_FLAG_LOCKSTEP,
    HIL_MODE_ARMED,
    HIL_MODE_CUSTOM,
    LOOPBACK,
    N_CONTROLS,
    controls_from_actuators,
    ports_for,
)
from trisitl.foundation.mavlink_io import UdpLink, mavlink

from autopilot.command_result import CommandResult, Result
from autopilot.commander.arming import FORCE_ARM_MAGIC
from autopilot.ekf import Ekf
from autopilot.estimator import GroundTruthEstimator
from autopilot.events import HOME_CHANGED, INFO, NOTICE, WARNING, MissionItemReached, StatusText
from autopilot.flight_stack import FlightStack
from autopilot.mission import MissionStore
from autopilot.mission_protocol import MissionProtocol
from autopilot.navigator.offboard import SetpointFrame
from autopilot.modes import Mode, mode_from_px4, px4_mode_name
from trisitl.foundation import px4_modes
from autopilot.params import INT32, ParamError, ParamStore
from autopilot.telemetry import DEFAULT_RATES, Streams, Telemetry, float_bytes_to_int32, int32_to_float_bytes
from autopilot.tlog import TlogWriter

MAV_RESULT = {
    Result.ACCEPTED: mavlink.MAV_RESULT_ACCEPTED,
    Result.TEMPORARILY_REJECTED: mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
    Result.DENIED: mavlink.MAV_RESULT_DENIED,
    Result.UNSUPPORTED: mavlink.MAV_RESULT_UNSUPPORTED,
    Result.FAILED: mavlink.MAV_RESULT_FAILED,
}
INTERNALS_PERIOD = 0.02  # s: controller internals into the log at 50 Hz
PLANT_HELLO_PERIOD = 1.0  # s of wall time between HEARTBEATs while the plant is silent
GCS_POLL_PERIOD = 0.001  # s of wall time between polls of the GCS sockets
PLANT_SILENT_AFTER = 2.0  # s of wall time without HIL_SENSOR before the plant counts as silent

# SET_POSITION_TARGET_* type_mask bits
TM_POS = 0b111
TM_VEL = 0b111000
TM_ACC = 0b111000000
TM_FORCE = 1 << 9
TM_YAW = 1 << 10
TM_YAW_RATE = 1 << 11
SUPPORTED_FRAMES = {f.value: f for f in SetpointFrame}


def default_state_dir(instance: int) -> Path:
    base = os.environ.get("XDG_STATE_HOME") or os.path.join(os.path.expanduser("~"), ".local", "state")
    return Path(base) / "trisitl" / f"instance-{instance}"


class AutopilotNode:
    def __init__(self, airframe: Airframe, instance: int = 0, state_dir: Path | None = None,
                 param_overrides: dict | None = None, log_path: Path | None = None, busy_poll: bool = False,
                 bind: str = LOOPBACK, quiet: bool = False):
        self.af = airframe
        self.ports = ports_for(instance)
        self.sysid = self.ports.system_id
        self.quiet = quiet
        self.busy_poll = busy_poll
        self.state_dir = Path(state_dir) if state_dir is not None else default_state_dir(instance)
        self.params = ParamStore(airframe.mass, self.state_dir / "params.json", param_overrides,
                                 on_change=self._param_changed)
        self.estimator = Ekf() if self.params.get_int("TRI_ESTIMATOR") == 1 else GroundTruthEstimator()
        store = MissionStore(self.state_dir / "mission.json")
        self.stack = FlightStack(airframe, self.params, self.estimator, store)
        self.fc = self.stack.commander
        if store.load_warning:
            self.params.load_warnings.append(store.load_warning)
        for w in self.params.load_warnings:
            self.fc.say(WARNING, w[-50:])
            self._log(w)
        self.telemetry = Telemetry(self.stack, self.sysid)
        self.tlog = TlogWriter(log_path) if log_path is not None else None
        traffic = self._traffic if self.tlog is not None else None
        self.plant = UdpLink((bind, 0), (LOOPBACK if bind == "0.0.0.0" else bind, self.ports.plant), self.sysid,
                             AUTOPILOT_COMPONENT_ID, on_traffic=traffic, remember_peers=False)
        self.gcs = UdpLink((bind, self.ports.gcs_local), (LOOPBACK, self.ports.gcs_remote), self.sysid,
                           AUTOPILOT_COMPONENT_ID, on_traffic=traffic)
        self.api = UdpLink((bind, self.ports.api_local), (LOOPBACK, self.ports.api_remote), self.sysid,
                           AUTOPILOT_COMPONENT_ID, on_traffic=self._traffic_in_only if traffic else None)
        self.links = {"gcs": self.gcs, "api": self.api}
        if isinstance(self.estimator, Ekf):  # the truth is not read, only logged: leave it undecoded
            self.plant.undecoded = frozenset({mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION})
        self.streams = {name: Streams(DEFAULT_RATES[name]) for name in self.links}
        self.handlers = {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_set_position_target_local_ned,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_set_position_target_global_int,
            "MISSION_COUNT": self._mission(lambda m, c: self.missions.on_count(m, c)),
            "MISSION_ITEM_INT": self._mission(lambda m, c: self.missions.on_item(m, c, legacy=False)),
            "MISSION_ITEM": self._mission(lambda m, c: self.missions.on_item(m, c, legacy=True)),
            "MISSION_REQUEST_LIST": self._mission(lambda m, c: self.missions.on_request_list(m, c)),
            "MISSION_REQUEST_INT": self._mission(lambda m, c: self.missions.on_request(m, c, legacy=False)),
            "MISSION_REQUEST": self._mission(lambda m, c: self.missions.on_request(m, c, legacy=True)),
            "MISSION_CLEAR_ALL": self._mission(lambda m, c: self.missions.on_clear_all(m, c)),
            "MISSION_SET_CURRENT": self._mission(lambda m, c: self.missions.on_set_current(m, c)),
            "TIMESYNC": self._on_timesync,
        }
        self.commands = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm_disarm,
            mavlink.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            mavlink.MAV_CMD_NAV_LAND: self._cmd_land,
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda m, c: self.fc.set_mode(Mode.RTL),
            mavlink.MAV_CMD_NAV_LOITER_UNLIM: lambda m, c: self.fc.set_mode(Mode.HOLD),
            mavlink.MAV_CMD_DO_SET_MODE: self._cmd_do_set_mode,
            mavlink.MAV_CMD_DO_REPOSITION: self._cmd_reposition,
            mavlink.MAV_CMD_DO_CHANGE_SPEED: self._cmd_change_speed,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_message_interval,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_request_capabilities,
            mavlink.MAV_CMD_GET_HOME_POSITION: lambda m, c: self._request(mavlink.MAVLINK_MSG_ID_HOME_POSITION, m, c),
            mavlink.MAV_CMD_MISSION_START: self._cmd_mission_start,
            mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: self._cmd_set_mission_current,
            mavlink.MAV_CMD_INJECT_FAILURE: self._cmd_inject_failure,
        }
        self.missions = MissionProtocol(self.fc, self._reply, self._say_to)
        self._mission_current_sent = None
        self._status_sent = None
        self._cmd_frame = None
        self._cmd_link = "gcs"
        self._pending_reply = None
        self.running = True
        self.plant_connected = False
        self._last_hello = -math.inf
        self._last_sensor_wall = -math.inf
        self._last_gcs_poll = -math.inf
        self._silence_reported = False
        self._next_internals = 0.0
        self._steps = 0
        self._answer = mavlink.MAVLink_hil_actuator_controls_message(0, [0.0] * N_CONTROLS, HIL_MODE_CUSTOM,
                                                                     HIL_FLAG_LOCKSTEP)

    # ================================================================ traffic
    def _traffic(self, raw: bytes, incoming: bool) -> None:
        self.tlog.write(raw)

    def _traffic_in_only(self, raw: bytes, incoming: bool) -> None:
        if incoming:
            self.tlog.write(raw)

    def _log(self, text: str) -> None:
        if not self.quiet:
            print(f"autopilot[{self.ports.instance}]: {text}", file=sys.stderr, flush=True)

    def _param_changed(self, name: str, value: float) -> None:
        if self.params.definition(name).reboot:
            self.fc.say(NOTICE, f"{name} takes effect at the next start")
        elif name.startswith("TRI_") or name.startswith("MPC_"):
            self.stack.apply_params()

    # =================================================================== loop
    def run(self, duration: float | None = None) -> int:
        """Serve until stopped (SIGINT/SIGTERM) or ``duration`` s of simulated time."""
        self._log(f"plant 127.0.0.1:{self.ports.plant}, GCS -> {self.ports.gcs_remote}, API -> {self.ports.api_remote}")
        try:
            while self.running:
                got = self._service_plant()
                self._service_gcs()
                if duration is not None and self.fc.time >= duration:
                    break
                if not got:
                    self._plant_silent()
                    if not self.busy_poll:
                        self._wait(0.01)
        finally:
            self.close()
        return 0

    def _plant_silent(self) -> None:
        """No HIL_SENSOR now. Before the first one, and when the plant has been silent for
        PLANT_SILENT_AFTER s of wall time, keep a 1 Hz wall-clock heartbeat going (BOOT or
        CRITICAL) so ground stations see why nothing moves; say so once."""
        now = time.monotonic()
        if now - self._last_sensor_wall < PLANT_SILENT_AFTER or now - self._last_hello < PLANT_HELLO_PERIOD:
            return
        self._last_hello = now
        if not self.plant_connected:  # tell the plant where we are
            self.plant.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_TRICOPTER, mavlink.MAV_AUTOPILOT_PX4,
                                                              0, 0, 0, 3))
        hb = self.telemetry.heartbeat()
        hb.system_status = mavlink.MAV_STATE_CRITICAL if self.plant_connected else mavlink.MAV_STATE_BOOT
        self._broadcast(hb)
        if not self._silence_reported:
            self._silence_reported = True
            text = (f"Simulator silent: no HIL_SENSOR for {PLANT_SILENT_AFTER:.0f} s" if self.plant_connected
                    else f"Waiting for the simulator on UDP {self.ports.plant}")
            self.fc.say(WARNING if self.plant_connected else NOTICE, text)
            self._drain_events()

    def _wait(self, timeout: float) -> None:
        import select

        select.select([self.plant.sock, self.gcs.sock, self.api.sock], [], [], timeout)

    def stop(self, *_args) -> None:
        self.running = False

    def close(self) -> None:
        for link in (self.plant, self.gcs, self.api):
            link.close()
        if self.tlog is not None:
            self.tlog.close()

    # ================================================================== plant
    def _service_plant(self) -> bool:
        msgs = self.plant.poll()
        gps = None
        for msg, _ in msgs:
            t = msg.get_type()
            if t == "HIL_SENSOR":
                self._on_hil_sensor(msg, gps)
                gps = None
            elif t == "HIL_STATE_QUATERNION":
                self._on_hil_state_quaternion(msg)
            elif t == "HIL_GPS":
                if gps is not None:
                    self._on_hil_gps(gps)
                gps = msg  # fused after the answer to the HIL_SENSOR it came with
        if gps is not None:  # a fix with no HIL_SENSOR after it
            self._on_hil_gps(gps)
        return bool(msgs)

    def _on_hil_state_quaternion(self, m) -> None:
        self.stack.ground_truth(m)

    def _on_hil_gps(self, m) -> None:
        self.stack.gps_fix(m)

    def _on_hil_sensor(self, m, gps=None) -> None:
        """One lockstep step: the flight stack's critical path, the answer to the plant, then the
        rest of the sample (aiding sensors, the GPS fix that came with it, the estimator's
        deferred work) while the plant integrates."""
        if self.tlog is not None:
            self.tlog.set_time(m.time_usec)
        out = self.stack.sensor_sample(m)
        answer = self._answer  # one message object, its fields set and packed (by pymavlink) every step
        answer.time_usec = m.time_usec
        if out.armed:
            answer.controls = controls_from_actuators(self.af, out.rotor_speeds, out.servo_angle)
            answer.mode = HIL_MODE_CUSTOM | HIL_MODE_ARMED
        else:
            answer.controls = [0.0] * N_CONTROLS
            answer.mode = HIL_MODE_CUSTOM
        self.plant.send(answer)
        self.stack.after_answer(gps)
        self._last_sensor_wall = time.monotonic()
        if not self.plant_connected or self._silence_reported:
            if self._silence_reported and self.plant_connected:
                self.fc.say(NOTICE, "Simulator back")
            self.plant_connected = True
            self._silence_reported = False
            self._log(f"plant connected at t={m.time_usec * 1e-6:.3f} s")
        self._steps += 1
        self._after_step(m.time_usec * 1e-6)

    def _after_step(self, t: float) -> None:
        self.missions.tick()
        self._drain_events()
        m = self.fc.mission
        state = (m.store.current, len(m.store.items), self.fc.mission_state())
        if state != self._mission_current_sent:
            self._mission_current_sent = state
            self._broadcast(self.telemetry.mission_current())
        status = (self.fc.mode, self.fc.armed, self.fc.failsafe)
        if status != self._status_sent:  # mode or arming changed: say so now, not at the next 1 Hz beat
            if self.tlog is not None and self._status_sent is not None and self._status_sent[1] and not status[1]:
                self.tlog.flush()  # disarmed: a flight is over, let readers of the log see all of it
            self._status_sent = status
            self._broadcast(self.telemetry.heartbeat())
        built = None  # a message due on both links at this step is built once and packed for each
        for name, link in self.links.items():
            due = self.streams[name].due(t)
            if not due:
                continue
            if built is None:
                built = {}
            for msg_name in due:
                if msg_name in built:
                    msg = built[msg_name]
                else:
                    msg = built[msg_name] = self.telemetry.builders[msg_name]()
                if msg is not None:
                    link.send(msg)
        if self.tlog is not None and t >= self._next_internals:
            self._next_internals = t + INTERNALS_PERIOD
            for msg in self.telemetry.controller_internals():
                self.tlog.write(self.gcs.pack(msg))
            ref = self.telemetry.position_target_local_ned()
            if ref is not None:
                self.tlog.write(self.gcs.pack(ref))

    def _drain_events(self) -> None:
        """What the flight stack queued, onto every link: STATUSTEXT, MISSION_ITEM_REACHED, HOME_POSITION."""
        events = self.stack.events
        if not events:
            return
        for ev in events.drain():
            if isinstance(ev, StatusText):
                for msg in self.telemetry.statustexts(ev.severity, ev.text):
                    self._broadcast(msg)
                if ev.severity <= WARNING:
                    self._log(ev.text)
            elif isinstance(ev, MissionItemReached):
                self._broadcast(mavlink.MAVLink_mission_item_reached_message(ev.seq))
            elif ev is HOME_CHANGED:
                self._broadcast(self.telemetry.home_position())

    def _broadcast(self, msg) -> None:
        if msg is None:
            return
        for link in self.links.values():
            link.send(msg)

    # ==================================================================== GCS
    def _service_gcs(self) -> None:
        now = time.monotonic()
        if now - self._last_gcs_poll < GCS_POLL_PERIOD:
            return  # in lockstep this runs every step: two empty recvfrom calls per step add up
        self._last_gcs_poll = now
        for name, link in self.links.items():
            for msg, addr in link.poll():
                handler = self.handlers.get(msg.get_type())
                if handler is None:
                    continue
                try:
                    handler(msg, (name, link, addr))
                except Exception as exc:  # a bug must not take the vehicle down: report, keep flying
                    self.fc.say(WARNING, f"error handling {msg.get_type()}: {exc}")
                    self._log(f"error handling {msg.get_type()} from {addr}: {exc!r}")
                self._drain_events()

    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.sysid) and tc in (0, AUTOPILOT_COMPONENT_ID)

    def _reply(self, ctx, msg) -> None:
        _, link, addr = ctx
        link.send(msg, addr)

    def _say_to(self, ctx, severity: int, text: str) -> None:
        for msg in self.telemetry.statustexts(severity, text):
            self._reply(ctx, msg)

    def _on_heartbeat(self, msg, ctx) -> None:
        pass  # the link already remembers the peer

    def _on_timesync(self, msg, ctx) -> None:
        if msg.tc1 == 0:
            self._reply(ctx, mavlink.MAVLink_timesync_message(int(self.fc.time * 1e9), msg.ts1))

    # --------------------------------------------------------------- commands
    def _ack(self, ctx, msg, command: int, result: CommandResult) -> None:
        if result.reason:
            sev = INFO if result.ok else (NOTICE if result.result is Result.UNSUPPORTED else WARNING)
            self._say_to(ctx, sev, result.reason)
        self._reply(ctx, mavlink.MAVLink_command_ack_message(command, MAV_RESULT[result.result], 0, 0,
                                                             msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_command_long(self, msg, ctx) -> None:
        if not self._for_us(msg):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._run_command(msg, ctx, msg.command, p, frame=None)

    def _on_command_int(self, msg, ctx) -> None:
        if not self._for_us(msg):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
        self._run_command(msg, ctx, msg.command, p, frame=msg.frame)

    def _run_command(self, msg, ctx, command: int, p, frame) -> None:
        self._cmd_frame = frame
        self._cmd_link = ctx[0]
        self._pending_reply = None
        fn = self.commands.get(command)
        if fn is None:
            result = CommandResult(Result.UNSUPPORTED, f"Command {command} not supported")
        else:
            result = fn(msg, p)
        self._ack(ctx, msg, command, result)
        if self._pending_reply is not None:  # REQUEST_MESSAGE: the ACK, then the message
            self._reply(ctx, self._pending_reply)
            self._pending_reply = None

    def _cmd_arm_disarm(self, msg, p) -> CommandResult:
        force = int(round(p[1])) == FORCE_ARM_MAGIC if math.isfinite(p[1]) else False
        if p[0] == 1.0:
            return self.fc.arm(force)
        if p[0] == 0.0:
            return self.fc.disarm(force)
        return CommandResult(Result.DENIED, "Arm/disarm: param1 must be 0 or 1")

    def _cmd_takeoff(self, msg, p) -> CommandResult:
        alt = p[6]
        if self._cmd_frame is not None and math.isfinite(alt):
            alt = self._altitude_amsl(alt, self._cmd_frame)
            if alt is None:
                return CommandResult(Result.UNSUPPORTED, f"Takeoff: frame {self._cmd_frame} not supported")
        return self.fc.takeoff(alt if math.isfinite(alt) else None)

    def _cmd_land(self, msg, p) -> CommandResult:
        return self.fc.land()

    def _cmd_do_set_mode(self, msg, p) -> CommandResult:
        if not math.isfinite(p[0]) or not (int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
            return CommandResult(Result.UNSUPPORTED, "Set mode: only PX4 custom modes are supported")
        main = int(p[1]) if math.isfinite(p[1]) else 0
        sub = int(p[2]) if math.isfinite(p[2]) else 0
        return self._set_px4_mode(main, sub)

    def _set_px4_mode(self, main: int, sub: int) -> CommandResult:
        mode = mode_from_px4(main, sub)
        if mode is None:
            return CommandResult(Result.UNSUPPORTED, f"Mode {px4_mode_name(main, sub)} not supported")
        return self.fc.set_mode(mode)

    def _on_set_mode(self, msg, ctx) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        if not msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result = CommandResult(Result.UNSUPPORTED, "Set mode: only PX4 custom modes are supported")
        else:
            result = self._set_px4_mode(*px4_modes.decode(msg.custom_mode))
        self._ack(ctx, msg, mavlink.MAVLINK_MSG_ID_SET_MODE, result)

    def _cmd_reposition(self, msg, p) -> CommandResult:
        speed = p[0] if math.isfinite(p[0]) and p[0] > 0 else None
        yaw = p[3] if math.isfinite(p[3]) else None
        lat, lon, alt = p[4], p[5], p[6]
        if self._cmd_frame is not None:  # COMMAND_INT: degE7 integers, altitude in the frame
            lat, lon = (lat * 1e-7 if lat not in (0, 0x7FFFFFFF) else math.nan), (lon * 1e-7 if lon not in (0, 0x7FFFFFFF) else math.nan)
            if math.isfinite(alt):
                alt = self._altitude_amsl(alt, self._cmd_frame)
                if alt is None:
                    return CommandResult(Result.UNSUPPORTED, f"Reposition: frame {self._cmd_frame} not supported")
        else:
            alt = self._altitude_amsl(alt, mavlink.MAV_FRAME_GLOBAL) if math.isfinite(alt) else math.nan
        e = self.fc.estimate
        origin = self.estimator.origin
        if e is None or origin is None:
            return CommandResult(Result.TEMPORARILY_REJECTED, "Reposition denied: no position estimate")
        if not (math.isfinite(lat) and math.isfinite(lon)):
            lat, lon = e.lat, e.lon
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            return CommandResult(Result.DENIED, "Reposition denied: latitude/longitude out of range")
        if alt is None or not math.isfinite(alt):
            alt = e.alt
        target = geodetic_to_ned(origin, lat, lon, alt)
        return self.fc.reposition(target, yaw, speed)

    def _cmd_change_speed(self, msg, p) -> CommandResult:
        return self.fc.change_speed(p[1])

    def _altitude_amsl(self, z: float, frame: int) -> float | None:
        if frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT):
            return z
        if frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            home = self.fc.home
            origin = self.estimator.origin
            if home is None or origin is None:
                return None
            return origin[2] - home[2] + z
        return None

    def _cmd_set_message_interval(self, msg, p) -> CommandResult:
        msg_id = int(p[0]) if math.isfinite(p[0]) else -1
        name = self.telemetry.ids.get(msg_id)
        if name is None or name == "AUTOPILOT_VERSION":
            return CommandResult(Result.UNSUPPORTED, f"Message {msg_id} cannot be streamed")
        interval = p[1]
        if not math.isfinite(interval) or (interval < 0 and interval != -1):
            return CommandResult(Result.DENIED, "Message interval must be -1, 0 or > 0 us")
        if 0 < interval < 1000:
            return CommandResult(Result.DENIED, "Message interval below 1000 us")
        self.streams[self._cmd_link].set_interval(name, interval)
        return CommandResult(Result.ACCEPTED)

    def _cmd_request_message(self, msg, p) -> CommandResult:
        msg_id = int(p[0]) if math.isfinite(p[0]) else -1
        return self._request(msg_id, msg, p)

    def _cmd_request_capabilities(self, msg, p) -> CommandResult:
        return self._request(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, msg, p)

    def _request(self, msg_id: int, msg, p) -> CommandResult:
        name = self.telemetry.ids.get(msg_id)
        if name is None:
            return CommandResult(Result.DENIED, f"Message {msg_id} not available")
        out = self.telemetry.builders[name]()
        if out is None:  # e.g. HOME_POSITION before the first fix: MAVSDK asks every 2 s, no text needed
            return CommandResult(Result.TEMPORARILY_REJECTED)
        self._pending_reply = out
        return CommandResult(Result.ACCEPTED)

    # ------------------------------------------------------------- parameters
    def _param_value(self, name: str):
        d = self.params.definition(name)
        v = self.params[name]
        if d.kind == INT32:
            return mavlink.MAVLink_param_value_message(name.encode(), int32_to_float_bytes(int(v)),
                                                       mavlink.MAV_PARAM_TYPE_INT32, len(self.params),
                                                       self.params.index[name])
        return mavlink.MAVLink_param_value_message(name.encode(), v, mavlink.MAV_PARAM_TYPE_REAL32,
                                                   len(self.params), self.params.index[name])

    def _on_param_request_list(self, msg, ctx) -> None:
        if not self._for_us(msg):
            return
        for name in self.params.names():
            self._reply(ctx, self._param_value(name))

    def _on_param_request_read(self, msg, ctx) -> None:
        if not self._for_us(msg):
            return
        if msg.param_index >= 0:
            names = self.params.names()
            if msg.param_index >= len(names):
                self._say_to(ctx, WARNING, f"Param index {msg.param_index} out of range")
                return
            name = names[msg.param_index]
        else:
            name = _param_name(msg.param_id)
            if name not in self.params.index:
                self._say_to(ctx, WARNING, f"Unknown parameter {name}")
                return
        self._reply(ctx, self._param_value(name))

    def _on_param_set(self, msg, ctx) -> None:
        if not self._for_us(msg):
            return
        name = _param_name(msg.param_id)
        if name not in self.params.index:
            self._say_to(ctx, WARNING, f"Param set: unknown parameter {name}")
            return
        d = self.params.definition(name)
        try:
            value = self._decode_param(d, msg.param_value, msg.param_type)
            self.params.set(name, value)
        except ParamError as exc:
            self._say_to(ctx, WARNING, f"Param refused: {exc}")
            self._log(f"refused PARAM_SET: {exc}")
        self._reply(ctx, self._param_value(name))  # new value, or the old one when refused

    def _decode_param(self, d, value: float, ptype: int) -> float:
        int_types = (mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_UINT32, mavlink.MAV_PARAM_TYPE_INT16,
                     mavlink.MAV_PARAM_TYPE_UINT16, mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_UINT8)
        if d.kind == INT32:
            if ptype not in int_types:
                raise ParamError(f"{d.name} is INT32, got type {ptype}")
            as_bytes = float_bytes_to_int32(value)  # PX4 bytewise encoding
            if d.minimum <= as_bytes <= d.maximum:
                return float(as_bytes)
            if math.isfinite(value) and value == int(value):  # a client that C-casts
                return float(value)
            return float(as_bytes)
        if ptype != mavlink.MAV_PARAM_TYPE_REAL32:
            raise ParamError(f"{d.name} is REAL32, got type {ptype}")
        return value

    # ------------------------------------------------------ offboard setpoints
    def _on_set_position_target_local_ned(self, msg, ctx) -> None:
        if not self._for_us(msg):
            return
        frame = SUPPORTED_FRAMES.get(msg.coordinate_frame)
        if frame is None:
            self._setpoint_refused(ctx, f"Setpoint frame {msg.coordinate_frame} not supported")
            return
        self._offboard(ctx, frame, msg.type_mask, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz),
                       (msg.afx, msg.afy, msg.afz), msg.yaw, msg.yaw_rate)

    def _on_set_position_target_global_int(self, msg, ctx) -> None:
        if not self._for_us(msg):
            return
        position = None
        if not msg.type_mask & TM_POS:
            origin = self.estimator.origin
            alt = self._altitude_amsl(msg.alt, msg.coordinate_frame)
            if origin is None or alt is None:
                self._setpoint_refused(ctx, f"Global setpoint frame {msg.coordinate_frame} not usable")
                return
            lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
            if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
                self._setpoint_refused(ctx, "Global setpoint out of range")
                return
            position = geodetic_to_ned(origin, lat, lon, alt)
        self._offboard(ctx, SetpointFrame.LOCAL_NED, msg.type_mask | (TM_POS if position is None else 0),
                       position or (0.0, 0.0, 0.0), (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz),
                       msg.yaw, msg.yaw_rate)

    def _offboard(self, ctx, frame, mask, pos, vel, acc, yaw, yaw_rate) -> None:
        if mask & TM_FORCE:
            self._setpoint_refused(ctx, "Force setpoints not supported")
            return
        r = self.fc.offboard_setpoint(
            frame,
            None if mask & TM_POS == TM_POS else pos,
            None if mask & TM_VEL == TM_VEL else vel,
            None if mask & TM_ACC == TM_ACC else acc,
            None if mask & TM_YAW else yaw,
            None if mask & TM_YAW_RATE else yaw_rate,
        )
        if not r.ok:
            self._setpoint_refused(ctx, r.reason)

    def _setpoint_refused(self, ctx, reason: str) -> None:
        # a stream at 20 Hz of bad setpoints must not flood the GCS: one notice a second
        now = self.fc.time
        if now - getattr(self, "_last_sp_warning", -math.inf) >= 1.0:
            self._last_sp_warning = now
            self._say_to(ctx, WARNING, reason)

    # --------------------------------------------------------------- missions
    def _mission(self, fn):
        def handler(msg, ctx):
            if self._for_us(msg):
                fn(msg, ctx)
        return handler

    def _cmd_inject_failure(self, msg, p) -> CommandResult:
        r = self.stack.failures.command(self.params.get_int("SYS_FAILURE_EN") == 1, p[0], p[1], p[2])
        result = Result(r.result)  # the same three words
        if result is Result.ACCEPTED:
            self.fc.say(WARNING, r.text)  # every link hears it, and the log keeps it
            self._drain_events()
            return CommandResult(result)
        return CommandResult(result, r.text)

    def _cmd_mission_start(self, msg, p) -> CommandResult:
        first = int(p[0]) if math.isfinite(p[0]) and p[0] > 0 else None
        if first is not None:
            r = self.fc.set_mission_current(first)
            if not r.ok:
                return r
        return self.fc.set_mode(Mode.MISSION)

    def _cmd_set_mission_current(self, msg, p) -> CommandResult:
        if not math.isfinite(p[0]) or p[0] < 0:
            return CommandResult(Result.DENIED, "Set mission current: bad item number")
        return self.fc.set_mission_current(int(p[0]))


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]


# ====================================================================== CLI
def add_arguments(p) -> None:
    p.add_argument("--instance", type=int, default=0, help="vehicle instance: ports + N, system id 1 + N")
    p.add_argument("--airframe", metavar="FILE", default=None, help="airframe description (TOML)")
    p.add_argument("--preset", default="default", help="default or paper (docs/sitl.md)")
    p.add_argument("--state-dir", metavar="DIR", default=None,
                   help="where parameters persist (default $XDG_STATE_HOME/trisitl/instance-N)")
    p.add_argument("--log", metavar="DIR", default="logs", help="write a .tlog flight log here (default ./logs)")
    p.add_argument("--no-log", action="store_true", help="write no flight log")
    p.add_argument("--bind", default=LOOPBACK, help="address to bind (default 127.0.0.1)")
    p.add_argument("--busy-poll", action="store_true", help="poll the plant socket without sleeping (for --speed max)")
    p.add_argument("--estimator", choices=("groundtruth", "ekf"), default=None,
                   help="state estimator (sets TRI_ESTIMATOR for this run; default: the parameter, the EKF)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a parameter for this run (not persisted); repeatable")
    p.add_argument("--quiet", action="store_true")


def log_file_name(instance: int) -> str:
    return time.strftime("%Y-%m-%d_%H-%M-%S") + f"_instance{instance}.tlog"


def run(args) -> int:
    from trisitl.foundation.airframe import load_airframe
    from trisitl.foundation.presets import preset

    airframe = load_airframe(args.airframe)
    overrides = dict(preset(args.preset)["params"])
    for item in args.param:
        name, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"trisitl autopilot: --param wants NAME=VALUE, got {item!r}")
        overrides[name.strip()] = value.strip()
    if args.estimator is not None:
        overrides["TRI_ESTIMATOR"] = 1 if args.estimator == "ekf" else 0
    log_path = None if args.no_log else Path(args.log) / log_file_name(args.instance)
    try:
        node = AutopilotNode(airframe, args.instance, Path(args.state_dir) if args.state_dir else None, overrides,
                             log_path, busy_poll=args.busy_poll, bind=args.bind, quiet=args.quiet)
    except ParamError as exc:
        print(f"trisitl autopilot: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"trisitl autopilot: error: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, node.stop)
    signal.signal(signal.SIGINT, node.stop)
    if log_path is not None and not args.quiet:
        print(f"autopilot[{args.instance}]: logging to {log_path}", file=sys.stderr)
    return node.run()
