"""The autopilot process: the MAVLink node around the pure flight stack.

Composed of the plant link (:mod:`.hil_link`), the GCS, API and view links
(:mod:`.gcs_links`) and the handlers behind them: commands
(:mod:`.commands`), parameters (:mod:`.params_protocol`), missions
(:mod:`.mission_protocol`), offboard setpoints (:mod:`.offboard_input`).
After every answered HIL_SENSOR the node drains the flight stack's event
queue onto every link, sends a HEARTBEAT at once when mode, arming or
failsafe changed, and the telemetry streams that are due (on the plant's
clock, :mod:`.telemetry`). The flight log is PX4's: a ULog file per flight
(:mod:`.ulogger`, sampled after the answer); a .tlog records what crosses the
wire plus the controller's internals (QGroundControl's telemetry replay).
"""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

from trisitl_foundation import cpu, lifetime
from trisitl_foundation.airframe import Airframe
from trisitl_foundation.hil import GCS_REMOTE_PORT, LOOPBACK, ports_for
from trisitl_foundation.mavlink_io import PeerWait, mavlink
from trisitl_foundation.signing import SigningKeyError, read_key_file

from autopilot.estimation.ekf import Ekf, ekf_from_params
from autopilot.estimation.estimator import GroundTruthEstimator
from autopilot.system.events import (
    CRITICAL,
    HOME_CHANGED,
    NOTICE,
    WARNING,
    FailsafeEvent,
    MissionItemReached,
    StatusText,
)
from autopilot.missions.fence_rally import validate_fence, validate_rally
from autopilot.flight_stack import FlightStack
from autopilot.mavlink.commands import CommandHandlers, NodeServices
from autopilot.mavlink.file_services import FileServices
from autopilot.mavlink.follow_target_input import FollowTargetInput
from autopilot.mavlink.gcs_links import GcsLinks, Peer
from autopilot.mavlink.hil_link import HilLink
from autopilot.mavlink.mission_protocol import MissionProtocol
from autopilot.mavlink.manual_control import ManualControlInput
from autopilot.mavlink.offboard_input import OffboardInput
from autopilot.mavlink.params_protocol import ParamsProtocol
from autopilot.mavlink.tunes import TuneInput
from autopilot.mavlink.ulogger import FlightLogger
from autopilot.mavlink.signing import SigningControl
from autopilot.mavlink.node_sockets import open_sockets
from autopilot.mavlink.telemetry import DEFAULT_RATES, Streams, Telemetry
from autopilot.missions.mission import MissionStore
from autopilot.system.params import ParamError, ParamStore
from autopilot.system.storage import remove_stale_temps
from autopilot.logger.tlog import TlogWriter

INTERNALS_PERIOD = 0.02  # s: controller internals into the log at 50 Hz
HOUSEKEEPING_PERIOD = 1.0  # s of wall time: the flight log flushed (a crash loses at most this), signing upkeep


def default_state_dir(instance: int) -> Path:
    base = os.environ.get("XDG_STATE_HOME") or os.path.join(os.path.expanduser("~"), ".local", "state")
    return Path(base) / "trisitl" / f"instance-{instance}"


class AutopilotNode:
    def __init__(
        self,
        airframe: Airframe,
        instance: int = 0,
        state_dir: Path | None = None,
        param_overrides: dict | None = None,
        log_path: Path | None = None,
        busy_poll: bool = False,
        bind: str = LOOPBACK,
        quiet: bool = False,
        gcs_port: int = GCS_REMOTE_PORT,
        signing_key: bytes | None = None,
        hil_port: int = 0,
        ulog_root: Path | None = None,
        log_serve: str = "ulg",
    ):
        self.af = airframe
        self.ports = ports_for(instance, gcs_port)
        self.sysid = self.ports.system_id
        self.quiet = quiet
        self.busy_poll = busy_poll
        self.state_dir = Path(state_dir) if state_dir is not None else default_state_dir(instance)
        for p in remove_stale_temps(self.state_dir):  # what writes killed midway left behind
            self._log(f"removed {p.name}, left by an interrupted write")
        self.params = ParamStore(
            airframe.mass, self.state_dir / "params.json", param_overrides, on_change=self._param_changed
        )
        self.estimator = (
            ekf_from_params(self.params) if self.params.get_int("TRI_ESTIMATOR") == 1 else GroundTruthEstimator()
        )
        store = MissionStore(self.state_dir / "mission.json")
        fence = MissionStore(self.state_dir / "fence.json", validate=validate_fence)
        rally = MissionStore(self.state_dir / "rally.json", validate=validate_rally)
        self.stack = FlightStack(airframe, self.params, self.estimator, store, fence_store=fence, rally_store=rally)
        self.fc = self.stack.commander
        self.events = self.stack.events
        self.params.load_warnings.extend(s.load_warning for s in (store, fence, rally) if s.load_warning)
        for w in self.params.load_warnings:
            self.fc.say(WARNING, w[-50:])
            self._log(w)
        self.telemetry = Telemetry(self.stack, self.sysid)
        self.tlog = TlogWriter(log_path) if log_path is not None else None
        self.ulog = (
            FlightLogger(ulog_root, self.stack, self.params, self.sysid, airframe.name, int(time.time() * 1e6))
            if ulog_root is not None
            else None
        )

        # the links
        sockets = open_sockets(self.ports, self.sysid, bind, hil_port, self.tlog)
        self.plant, self.gcs, self.api, self.view_link = sockets.plant, sockets.gcs, sockets.api, sockets.view
        if isinstance(self.estimator, Ekf):  # the truth is not read, only logged: leave it undecoded
            self.plant.undecoded = frozenset({mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION})
        self.links = GcsLinks(
            self.gcs, self.api, self.sysid, self._statustexts, self.fc.say, self.drain_events, self._log, self.view_link
        )
        self.hil = HilLink(
            self.plant,
            self.stack,
            airframe,
            self.tlog,
            self._after_step,
            self.links.broadcast,
            self.telemetry.status.heartbeat,
            self.drain_events,
            self._log,
            self.telemetry.status.sys_status,
        )
        self.hil.truth_first = not isinstance(self.estimator, Ekf)  # ground truth: a sample waits for its truth
        self.telemetry.sensors.truth = self.hil.truth  # HIL_STATE_QUATERNION, for a link that asks for it

        # what arrives on the ground-station links
        self.streams = {name: Streams(DEFAULT_RATES[name]) for name in self.links.links}
        self._streamed = tuple((link, self.streams[name]) for name, link in self.links.links.items())
        self.commands = CommandHandlers(
            NodeServices(self.stack, self.params, self.telemetry, self.streams, self.drain_events), self.links
        )
        self.param_protocol = ParamsProtocol(self.params, self.links, self._log)
        self.offboard = OffboardInput(self.stack, self.links)
        self.manual = ManualControlInput(self.stack, self.links)
        self.missions = MissionProtocol(self.fc, self.links.reply, self.links.say_to)
        self.signing = SigningControl(
            self.state_dir, self.links, lambda: self.fc.armed, self.fc.say, self._log, signing_key
        )
        self.signing.register()
        self.links.route("HEARTBEAT", self._on_heartbeat, addressed=False)
        self.links.route("TIMESYNC", self._on_timesync, addressed=False)
        self.commands.register()
        if self.ulog is not None:  # every command into the log's vehicle_command, then handled
            for name in ("COMMAND_LONG", "COMMAND_INT"):
                self.links.handlers[name] = self._logged_command(self.links.handlers[name])
        self.param_protocol.register()
        self.offboard.register()
        self.manual.register()
        FollowTargetInput(self.stack, self.links).register()
        self.tunes = TuneInput(self.links)
        self.tunes.register()
        for msg_type, handler in self.missions.handlers().items():
            self.links.route(msg_type, handler)
        self.files = FileServices(
            self.state_dir,
            log_path,
            self.ports.instance,
            self.tlog,
            self.params,
            lambda: self.fc.armed,
            self.links,
            ulog=self.ulog,
            serve=log_serve,
        )  # LOG_* and MAVLink FTP
        self.files.register()

        self._mission_current_sent: tuple | None = None
        self._status_sent: tuple | None = None
        self._next_internals = 0.0
        self._log_stop_said = False
        self.running = True
        self._check_log()

    # ================================================================ events
    def _statustexts(self, severity: int, text: str) -> list:
        """Every STATUSTEXT the vehicle sends is built here: into the flight log too ('L', with its time)."""
        if self.ulog is not None:
            self.ulog.text(severity, text)
        return self.telemetry.status.statustexts(severity, text)

    def _logged_command(self, handler):
        def handle(msg, peer):
            self.ulog.command(msg, (msg.get_srcSystem(), msg.get_srcComponent()))
            return handler(msg, peer)

        return handle

    def _log(self, text: str) -> None:
        if not self.quiet:
            print(f"autopilot[{self.ports.instance}]: {text}", file=sys.stderr, flush=True)

    def _param_changed(self, name: str, value: float) -> None:
        """Announced on every link (the flight stack rebuilds what it built from ``name`` itself)."""
        self.param_protocol.changed(name)
        if self.ulog is not None:
            self.ulog.param_changed(name, value)
        if self.params.definition(name).reboot:
            self.fc.say(NOTICE, f"{name} takes effect at the next start")

    # =================================================================== loop
    def run(self, duration: float | None = None) -> int:
        """Serve until stopped (SIGINT/SIGTERM) or ``duration`` s of simulated time.

        Between samples the node waits on all its sockets (:class:`PeerWait`: a spin while the machine has a
        core for it, else a blocking wait; ``busy_poll``: spin only), then reads the plant's datagram, and the
        ground-station sockets when the wait found them readable, else at most every GCS_POLL_PERIOD of wall
        time (a lockstep stream of samples need not leave the wait a moment to notice them)."""
        gcs = ", ".join(str(p) for p in self.ports.gcs_remotes)
        self._log(
            f"plant 127.0.0.1:{self.ports.plant}, GCS -> {gcs}, API -> {self.ports.api_remote}, "
            f"view link {self.ports.view_local}"
        )
        service_plant, service_gcs, fc, files = self.hil.service, self.links.service, self.fc, self.files
        waiter = PeerWait([self.plant.sock, *self.links.sockets()], busy=self.busy_poll)
        self.waiter = waiter
        plant_fd = self.plant.sock.fileno()
        clock = time.monotonic
        next_housekeeping = clock() + HOUSEKEEPING_PERIOD
        try:
            while self.running:
                plant_ready = gcs_ready = False
                if waiter.wait(0.001 if files.busy else 0.01):  # a log or file transfer: come back soon
                    for fd, _ in waiter.ready:
                        if fd == plant_fd:
                            plant_ready = True
                        else:
                            gcs_ready = True
                got = plant_ready and service_plant()
                if duration is not None and fc.time >= duration:
                    break
                service_gcs(force=gcs_ready)  # not forced: rate-limited by wall time inside
                files.pump()
                if not got:
                    self.hil.silent()
                now = clock()
                if now >= next_housekeeping:
                    next_housekeeping = now + HOUSEKEEPING_PERIOD
                    self.housekeeping(now)
        finally:
            waiter.close()
            self.close()
        return 0

    def stop(self, *_args) -> None:
        self.running = False

    def housekeeping(self, now: float) -> None:
        """Every HOUSEKEEPING_PERIOD of wall time: the mission's current item to its file (at most once per
        PROGRESS_WRITE_PERIOD of plant time while armed, at once when disarmed), the flight log to the file,
        the signing timestamp's upkeep."""
        fc = self.fc
        if fc.mission.unsaved:
            fc.mission.flush(fc.time, force=not fc.armed)
        if self.tlog is not None:
            self.tlog.flush()
        if self.ulog is not None:
            self.ulog.flush()
        self._check_log()
        self.signing.tick(now)

    def _check_log(self) -> None:
        """Once, as PX4's logger: the flight log stopped (less than 50 MiB free, a failed write); flying goes on."""
        for writer in (self.tlog, self.ulog):
            if writer is not None and writer.stopped and not self._log_stop_said:
                self._log_stop_said = True
                self.fc.say(CRITICAL, f"[logger] {writer.stopped}")

    def close(self) -> None:
        self._log(f"HIL link: {self.hil.counts()} (plant sessions {self.hil.sessions})")
        if self.fc.mission.unsaved:
            self.fc.mission.flush(self.fc.time, force=True)
        self.signing.close()
        self.plant.close()
        self.links.close()
        if self.tlog is not None:
            self.tlog.close()
        if self.ulog is not None:
            self.ulog.close()

    # ======================================================= after each step
    def _after_step(self, t: float) -> None:
        """After every answered HIL_SENSOR: missions, events, status, due telemetry, the logs."""
        self.missions.tick()
        self.drain_events()
        if self.ulog is not None:  # after the events: a disarm's STATUSTEXT is in the flight it ends
            self.ulog.step(t)
        fc = self.fc
        m = fc.mission
        state = (m.store.current, len(m.store.items), fc.plans.mission_state())
        if state != self._mission_current_sent:
            self._mission_current_sent = state
            self.links.broadcast(self.telemetry.status.mission_current())
        status = (fc.mode, fc.armed, fc.failsafe)
        if status != self._status_sent:  # mode or arming changed: say so now, not at the next 1 Hz beat
            if self.tlog is not None and self._status_sent is not None and self._status_sent[1] and not status[1]:
                self.tlog.flush()  # disarmed: a flight is over, let readers of the log see all of it
            self._status_sent = status
            self.links.broadcast(self.telemetry.status.heartbeat())
            self.links.broadcast(self.telemetry.builders["CURRENT_MODE"]())
        built: dict | None = None  # a message due on both links at this step is built once and packed for each
        for link, streams in self._streamed:
            due = streams.due(t)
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
            for msg in self.telemetry.state.controller_internals():
                self.tlog.write(self.gcs.pack(msg))
            ref = self.telemetry.state.position_target_local_ned()
            if ref is not None:
                self.tlog.write(self.gcs.pack(ref))

    def drain_events(self) -> None:
        """What the flight stack queued, onto every link: STATUSTEXT, MISSION_ITEM_REACHED, HOME_POSITION."""
        events = self.events
        if not events:
            return
        broadcast = self.links.broadcast
        for ev in events.drain():
            if isinstance(ev, StatusText):
                for msg in self._statustexts(ev.severity, ev.text):
                    broadcast(msg)
                if ev.severity <= WARNING:
                    self._log(ev.text)
            elif isinstance(ev, MissionItemReached):
                broadcast(mavlink.MAVLink_mission_item_reached_message(ev.seq))
            elif ev is HOME_CHANGED:
                broadcast(self.telemetry.state.home_position())
            elif isinstance(ev, FailsafeEvent):  # every failsafe transition in the console log, on the plant clock
                self._log(f"failsafe {ev.kind}: {ev.name} (action {ev.action}) at t={self.fc.time:.3f} s")

    # ============================================== small ground-station messages
    def _on_heartbeat(self, msg, peer: Peer) -> None:
        # a ground station's: the data link is alive (the link already remembers the peer); not the view link's,
        # whose viewer watches only (the vehicle flies the same with it or without it)
        if msg.type == mavlink.MAV_TYPE_GCS and peer.name != "view":
            self.fc.gcs_heartbeat()

    def _on_timesync(self, msg, peer: Peer) -> None:
        if msg.tc1 == 0:
            self.links.reply(peer, mavlink.MAVLink_timesync_message(int(self.fc.time * 1e9), msg.ts1))


# ====================================================================== CLI
def add_arguments(p) -> None:
    p.add_argument("--instance", type=int, default=0, help="vehicle instance: ports + N, system id 1 + N")
    p.add_argument("--airframe", metavar="FILE", default=None, help="airframe description (TOML)")
    p.add_argument("--preset", default="default", help="default or paper (docs/sitl.md)")
    p.add_argument(
        "--state-dir",
        metavar="DIR",
        default=None,
        help="where parameters persist (default $XDG_STATE_HOME/trisitl/instance-N)",
    )
    p.add_argument(
        "--log",
        metavar="DIR",
        default="logs",
        help="write the flight logs here (default ./logs): ULog files DIR/YYYY-MM-DD/HH_MM_SS.ulg "
        "(SDLOG_MODE, SDLOG_PROFILE; docs/logs.md), and the .tlog with --tlog",
    )
    p.add_argument("--no-log", action="store_true", help="write no flight log")
    p.add_argument(
        "--tlog",
        action="store_true",
        help="also record the links as a .tlog in the --log folder (QGroundControl's telemetry replay; "
        "ground truth and the controller's internals for trisitl plot and view): about 15 %% of the "
        "lockstep speed (docs/logs.md)",
    )
    p.add_argument(
        "--ulog-dir",
        metavar="DIR",
        default=None,
        help="the ULog files' folder (default: the --log folder; a fleet's vehicle: LOG/instanceN)",
    )
    p.add_argument(
        "--log-serve",
        choices=("ulg", "tlog"),
        default="ulg",
        help="the logs LOG_REQUEST_LIST lists and LOG_REQUEST_DATA sends: the ULog files (default, as "
        "PX4) or the .tlog recordings (QGroundControl's telemetry replay; records the .tlog as --tlog)",
    )
    p.add_argument("--bind", default=LOOPBACK, help="address to bind (default 127.0.0.1)")
    p.add_argument(
        "--busy-poll",
        action="store_true",
        help="spin on the sockets between samples, never block (default: a short adaptive spin, then a "
        "blocking wait, so that pairs sharing the cores do not starve each other)",
    )
    cpu.add_cpu_argument(p)
    lifetime.add_exit_with_argument(p, "the autopilot")
    p.add_argument(
        "--gcs-port",
        type=int,
        default=GCS_REMOTE_PORT,
        metavar="PORT",
        help="the shared ground-station port the GCS link sends to, besides the instance's own 14550+N "
        "(default 14550, as every PX4 SITL instance; 0: the own port only)",
    )
    p.add_argument(
        "--hil-port",
        type=int,
        default=0,
        metavar="PORT",
        help="the local UDP port of the plant link (default 0: any free one); for a plant paired with "
        "this autopilot only, `trisitl plant --autopilot 127.0.0.1:PORT`",
    )
    p.add_argument(
        "--estimator",
        choices=("groundtruth", "ekf"),
        default=None,
        help="state estimator (sets TRI_ESTIMATOR for this run; default: the parameter, the EKF)",
    )
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="set a parameter for this run (not persisted); repeatable",
    )
    p.add_argument(
        "--signing-key",
        metavar="FILE",
        default=None,
        help="MAVLink 2 signing of the GCS and API links with this key (64 hex digits, or a passphrase "
        "as MAVProxy's 'signing key'), stored in the state dir; docs/safety.md",
    )
    p.add_argument("--quiet", action="store_true")


def log_file_name(instance: int) -> str:
    return time.strftime("%Y-%m-%d_%H-%M-%S") + f"_instance{instance}.tlog"


def tlog_path(args) -> Path | None:
    """Where this run records its .tlog: only with ``--tlog`` (or ``--log-serve tlog``, which serves
    them), in the ``--log`` folder; None with ``--no-log``. The ULog files are the flight log."""
    wanted = getattr(args, "tlog", False) or getattr(args, "log_serve", "ulg") == "tlog"
    return Path(args.log) / log_file_name(args.instance) if wanted and not args.no_log else None


def run(args) -> int:
    from trisitl_foundation.airframe import load_airframe
    from trisitl_foundation.presets import preset

    if getattr(args, "cpu", None) is not None:
        try:
            cpu.pin(args.cpu)
        except ValueError as exc:
            print(f"trisitl autopilot: error: {exc}", file=sys.stderr)
            return 2
    airframe = load_airframe(args.airframe)
    overrides = dict(preset(args.preset)["params"])
    for item in args.param:
        name, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"trisitl autopilot: --param wants NAME=VALUE, got {item!r}")
        overrides[name.strip()] = value.strip()
    if args.estimator is not None:
        overrides["TRI_ESTIMATOR"] = 1 if args.estimator == "ekf" else 0
    log_path = tlog_path(args)
    try:
        key = read_key_file(args.signing_key) if args.signing_key else None
        node = AutopilotNode(
            airframe,
            args.instance,
            Path(args.state_dir) if args.state_dir else None,
            overrides,
            log_path,
            busy_poll=args.busy_poll,
            bind=args.bind,
            quiet=args.quiet,
            gcs_port=args.gcs_port,
            signing_key=key,
            hil_port=getattr(args, "hil_port", 0),
            ulog_root=None if args.no_log else Path(getattr(args, "ulog_dir", None) or args.log),
            log_serve=getattr(args, "log_serve", "ulg"),
        )
    except (ParamError, SigningKeyError) as exc:
        print(f"trisitl autopilot: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"trisitl autopilot: error: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, node.stop)
    signal.signal(signal.SIGINT, node.stop)
    lifetime.exit_with(getattr(args, "exit_with", None))
    if log_path is not None and not args.quiet:
        print(f"autopilot[{args.instance}]: logging to {log_path}", file=sys.stderr)
    return node.run()
