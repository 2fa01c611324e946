"""Nothing an operator or a client does can flip the vehicle (the issue's tests).

In-process (SimulatedVehicle, ground truth, no sockets), on the plant's truth:

1. every mode change (Hold, Land, Takeoff, RTL, Position, Mission, Offboard, Orbit by
   DO_ORBIT, Altitude) at moments of every phase of a mission-plus-RTL flight, and from an orbit at speed;
2. offboard setpoints of every kind and frame, from the ground and in the air; attitude and
   body-rate setpoints beyond the tilt limit;
3. the reproductions the issue reported (flips and a failure detector trip on
   the old flight controller);
4. saturation: rotors and servo at their limits keep the vehicle upright and
   the integrator frozen.

Each flight is watched step by step (:class:`Watch`): peak tilt (body z from
the vertical, from the plant's quaternion), the largest step of the
reference acceleration between consecutive control steps, the failure
detector, ground contact and (offboard) the truth's speeds.

The bound on the acceleration step is PX4's jerk limit: ACC_STEP_MAX =
MPC_JERK_MAX (8 m/s^3) x the 4 ms control step = 0.032 m/s^2, plus a quarter
for rounding. The offboard tracker and Hold/Position keep MPC_JERK_MAX by
construction; the mission's smooth legs keep MPC_JERK_AUTO (4 m/s^3); the
shaped references of Takeoff, Land and RTL pass their trapezoid through a
critically damped model (omega = 4 rad/s) whose jerk after a step of the
trapezoid's acceleration is at most about omega |da| / e (6 m/s^3 for a
reversal at 2 m/s^2), and whose restart at a mode change is set so that its
first acceleration is the last one and its first jerk zero (measured over
the sweep: 0.032 m/s^2 per step at most). A reference that restarted from
the vehicle at rest would step by 2 omega v at once (16 m/s^2 from a 2 m/s
climb; the old flight controller measured 11.6 to 15.8 m/s^2 in the
reproductions of section 3).
"""

from __future__ import annotations

import copy
import math

import pytest

from autopilot.missions.mission import FRAME_LOCAL_NED, NAV_TAKEOFF, NAV_WAYPOINT, MissionItem, MissionStore
from autopilot.system.modes import LandedState, Mode
from autopilot.navigator.offboard import SetpointFrame
from autopilot.navigator.orbit import OrbitRequest
from autopilot.motion_planning.setpoint_tracker import K_P
from trisitl_foundation.rotations import rot_from_euler, rot_to_quat
from trisitl.headless import SimulatedVehicle

DT = 0.004  # s, plant step = control period (TRI_CTRL_RATE 250 Hz)
TILT_MAX = 45.0  # deg, MPC_TILTMAX_AIR
TILT_MARGIN = 5.0  # deg
ACC_STEP_MAX = 1.25 * 8.0 * DT  # m/s^2 per control step: MPC_JERK_MAX x DT (see the module docstring)
SPEED_MARGIN = 0.3  # m/s over MPC_XY_VEL_MAX / MPC_Z_VEL_MAX_UP / _DN on the truth
WINDOW = 3.0  # s flown after a switch
LANDING_MODES = (Mode.LAND, Mode.RTL)  # the modes that may put the vehicle on the ground


class Watch:
    """Called before every plant step: records what the assertions need."""

    def __init__(self):
        self.r22_min = 1.0  # the least vertical body z seen (R[2][2] = cos tilt): the peak tilt, below
        self.acc_step = 0.0  # m/s^2, peak |a_k - a_(k-1)| of the reference
        self.acc_step_t = None
        self.speed_xy = self.speed_up = self.speed_dn = 0.0  # m/s, peaks of the truth
        self.min_height = math.inf  # m above the ground (plant truth)
        self.touched = False  # back on the ground after having left it
        self.left_ground = False
        self.always_armed = True
        self._a = None

    @property
    def tilt(self) -> float:
        """deg, peak (acos falls as R[2][2] grows: the peak is at the least R[2][2])."""
        return math.degrees(math.acos(max(-1.0, min(1.0, self.r22_min))))

    def __call__(self, v: SimulatedVehicle) -> None:
        p = v.plant  # its state fields as they are, read every step
        w, x, y, z = p.qw, p.qx, p.qy, p.qz
        r22 = 1.0 - 2.0 * (x * x + y * y) / (w * w + x * x + y * y + z * z)
        if r22 < self.r22_min:
            self.r22_min = r22
        ref = v.commander.reference
        a = ref.acceleration if ref is not None and v.commander.armed else None
        if a is not None and self._a is not None:
            d = math.dist(a, self._a)
            if d > self.acc_step:
                self.acc_step, self.acc_step_t = d, p.time
        self._a = a
        vx, vy, vz = p.vx, p.vy, p.vz
        self.speed_xy = max(self.speed_xy, math.hypot(vx, vy))
        self.speed_up = max(self.speed_up, -vz)
        self.speed_dn = max(self.speed_dn, vz)
        if self.left_ground:
            self.min_height = min(self.min_height, p.cfg.ground_z - p.pz)
        on_ground = p.on_ground
        self.touched = self.touched or (on_ground and self.left_ground)  # a start on the ground is no touch
        self.left_ground = self.left_ground or not on_ground
        self.always_armed = self.always_armed and v.commander.armed

    def summary(self) -> str:
        return (
            f"peak tilt {self.tilt:.1f} deg, max reference acceleration step {self.acc_step:.3f} m/s^2"
            f" (t={self.acc_step_t}), min height {self.min_height:.2f} m, speeds xy {self.speed_xy:.2f}"
            f" up {self.speed_up:.2f} down {self.speed_dn:.2f} m/s"
        )


def assert_upright(
    v: SimulatedVehicle, watch: Watch, may_land: bool = False, what: str = "", acc_step: bool = True
) -> None:
    """``acc_step=False`` leaves the acceleration step to the caller."""
    where = f"{what}: {watch.summary()}"
    assert not any("Failure detector" in text for text in v.texts()), where
    assert v.commander.failsafe != "attitude failure", where
    assert watch.tilt < TILT_MAX + TILT_MARGIN, where
    if acc_step:  # MPC_JERK_MAX x DT, of this vehicle's parameters
        assert watch.acc_step <= ACC_STEP_MAX * v.params["MPC_JERK_MAX"] / 8.0, where
    if not may_land:
        assert watch.always_armed and v.commander.armed, where
        assert not watch.touched, where


def assert_speeds_limited(v: SimulatedVehicle, watch: Watch, what: str = "") -> None:
    p = v.params
    where = f"{what}: {watch.summary()}"
    assert watch.speed_xy <= p["MPC_XY_VEL_MAX"] + SPEED_MARGIN, where
    assert watch.speed_up <= p["MPC_Z_VEL_MAX_UP"] + SPEED_MARGIN, where
    assert watch.speed_dn <= p["MPC_Z_VEL_MAX_DN"] + SPEED_MARGIN, where


def run_to(v: SimulatedVehicle, t: float, each=None) -> None:
    """Fly until plant time ``t``."""
    n = int(round((t - v.plant.time) / DT))
    if n > 0:
        v.run(n * DT, each)


def streamer(frame: SetpointFrame, p=None, vel=None, acc=None, yaw=None, yaw_rate=None, watch=None, every=5):
    """each_step streaming one setpoint at 250 / every Hz (50 Hz by default), then watching."""

    def each(v):
        if int(round(v.plant.time / DT)) % every == 0:
            r = v.commander.nav_commands.offboard_setpoint(frame, p, vel, acc, yaw, yaw_rate)
            assert r.ok, r.reason
        if watch is not None:
            watch(v)

    return each


# ================================================== 1. the mode-change sweep
MISSION_ROWS = [  # take off to 3 m, 8 m north, a corner flown through, 6 m east (then Hold, then RTL at 6 m)
    (NAV_TAKEOFF, 0.0, 0.0, -3.0),
    (NAV_WAYPOINT, 8.0, 0.0, -3.0),
    (NAV_WAYPOINT, 8.0, 6.0, -3.0),
]
RTL_START = 17.0  # s: the mission is done (15.2 s) and the vehicle holds at (8, 6, -3); RTL commanded here
# moments (plant time, s) of every phase, from the flight's log: the mission's climb (accelerating
# at 0.8 s, at 1.5 m/s at 1.6 s, braking at 2.6 s), the cruise (accelerating at 5.2 s, at 2.9 m/s
# at 6.5 s), the corner (turning through it at 0.6 m/s at 9.9 s); RTL's climb to 6 m (at 1.85 m/s up,
# 1.7 s after RTL_START), its return (at 3 m/s, after 6.0 s), its descent at 0.7 m/s
# (after 12 s, 5.3 m up) and its last metre (after 18.13 s: 1 m, 18.84 s: 0.5 m, 19.27 s: 0.2 m above the ground).
# Each case switches at its moment, having been watched for the 0.1 s before
MOMENTS = {
    "climb accelerating": 0.8,
    "climb": 1.6,
    "climb braking": 2.6,
    "cruise accelerating": 5.2,
    "cruise": 6.5,
    "corner": 9.9,
    "rtl climb 2 m/s": RTL_START + 1.7,
    "rtl return": RTL_START + 6.0,
    "rtl descent": RTL_START + 12.0,
    "rtl flare 1 m": RTL_START + 18.13,
    "rtl flare 0.5 m": RTL_START + 18.84,
    "rtl flare 0.2 m": RTL_START + 19.27,
}
TARGETS = [
    Mode.HOLD,
    Mode.LAND,
    Mode.TAKEOFF,
    Mode.RTL,
    Mode.POSCTL,
    Mode.MISSION,
    Mode.OFFBOARD,
    Mode.ORBIT,
    Mode.ALTCTL,
]
ORBIT_CENTRE_OFFSET = (6.0, 0.0)  # m: Orbit by DO_ORBIT, a 10 m circle at 2 m/s, 4 m from the vehicle
# Altitude flies an attitude (sticks centred: level, holding the height), not a jerk-limited reference:
# its switch levels the vehicle at once, as PX4's does, and the reference-acceleration step is not asserted
NOT_JERK_LIMITED = (Mode.ALTCTL,)


def enter_orbit(c, here):
    return c.nav_commands.orbit(
        OrbitRequest(10.0, 2.0, None, (here[0] + ORBIT_CENTRE_OFFSET[0], here[1] + ORBIT_CENTRE_OFFSET[1]), None)
    )


def mission_store() -> MissionStore:
    store = MissionStore()
    store.replace(
        [
            MissionItem(i, FRAME_LOCAL_NED, cmd, int(i == 0), 1, 0.0, 0.5, 0.0, math.nan, x, y, z)
            for i, (cmd, x, y, z) in enumerate(MISSION_ROWS)
        ]
    )
    return store


def watched_before(v: SimulatedVehicle) -> tuple[SimulatedVehicle, Watch]:
    """A copy of ``v`` flown on 0.1 s under a new watch (the steps before a switch are watched
    too), and the watch: the cases of one moment all fly those steps the same, so they are flown once."""
    v = copy.deepcopy(v)
    watch = Watch()
    run_to(v, v.plant.time + 0.1, watch)
    return v, watch


@pytest.fixture(scope="module")
def snapshots(airframe):
    """The vehicle at each moment of the flight, and its watch over the 0.1 s before it (deep
    copies: each case flies on from one)."""
    v = SimulatedVehicle(airframe, param_overrides={"RTL_RETURN_ALT": 6.0}, mission_store=mission_store())
    v.run(0.2)
    assert v.commander.set_mode(Mode.MISSION).ok and v.commander.arm().ok
    snaps = {}
    for name, t in sorted(MOMENTS.items(), key=lambda kv: kv[1]):
        if t > RTL_START and v.commander.mode is not Mode.RTL:
            run_to(v, RTL_START)
            assert v.commander.mode is Mode.HOLD and v.commander.plans.mission_state() == "complete"
            assert v.commander.set_mode(Mode.RTL).ok
        run_to(v, t - 0.1)
        assert v.commander.armed and not v.plant.on_ground, name
        snaps[name] = watched_before(v)
    return snaps


# 0.2 m above the ground descending at 0.7 m/s is inside the stopping distance (v^2 / (2 MPC_ACC_VERT)
# = 0.12 m, plus the 0.25 s it takes MPC_JERK_MAX to build that deceleration): a switch there may land
# (softly); from 0.5 m up, every switch stops or climbs clear of the ground.
INSIDE_STOPPING_DISTANCE = {"rtl flare 0.2 m"}
SWEEP = [
    pytest.param(moment, mode, id=f"{moment}-{mode.name}")
    for moment in MOMENTS
    for mode in TARGETS
    if mode is not (Mode.RTL if moment.startswith("rtl") else Mode.MISSION)
]  # not the mode it flies


@pytest.mark.parametrize("moment, mode", SWEEP)
def test_mode_change_at_any_moment_keeps_the_vehicle_upright(snapshots, moment, mode):
    v, watch = copy.deepcopy(snapshots[moment])  # at the moment, watched over the 0.1 s before it
    c = v.commander
    mode_before, landing_before = c.mode, c.navigator.active.landing
    if mode is Mode.OFFBOARD:  # a client streaming "stay here", started before the switch as MAVSDK does
        here = v.plant.state.position
        assert c.nav_commands.offboard_setpoint(SetpointFrame.LOCAL_NED, here, None, None, c.yaw, None).ok
        each = streamer(SetpointFrame.LOCAL_NED, p=here, yaw=c.yaw, watch=watch)
        r = c.set_mode(mode)
    elif mode is Mode.ORBIT:
        each = watch
        r = enter_orbit(c, v.plant.state.position)
    else:
        each = watch
        r = c.set_mode(mode)
    assert r.ok, r.reason
    run_to(v, v.plant.time + WINDOW, each)
    # Land and RTL may land; a switch to the mode already flying (RTL in RTL) keeps its landing
    may_land = mode in LANDING_MODES or (landing_before and mode is mode_before) or moment in INSIDE_STOPPING_DISTANCE
    assert_upright(v, watch, may_land, f"{mode.name} at {moment}", acc_step=mode not in NOT_JERK_LIMITED)


@pytest.fixture(scope="module")
def orbiting(airframe):
    """Orbiting a 10 m circle at 2 m/s (on it and at speed), the sweep's mission loaded."""
    v = SimulatedVehicle(airframe, mission_store=mission_store())
    v.run(0.2)
    assert v.commander.arm().ok and v.commander.nav_commands.takeoff().ok
    v.run(6.0)
    assert enter_orbit(v.commander, v.plant.state.position).ok
    v.run(12.0)
    assert v.commander.navigator.modes[Mode.ORBIT].s == pytest.approx(2.0, abs=1e-3)
    return watched_before(v)


@pytest.mark.parametrize(
    "mode",
    [m for m in TARGETS if m is not Mode.ORBIT] + ["new orbit"],
    ids=lambda m: m if isinstance(m, str) else m.name,
)
def test_mode_change_from_an_orbit_keeps_the_vehicle_upright(orbiting, mode):
    """From 2 m/s around a 10 m circle to every other mode, and to a new orbit (centre 6 m north)."""
    v, watch = copy.deepcopy(orbiting)  # watched over the 0.1 s before the switch
    c = v.commander
    each = watch
    if mode == "new orbit":
        r = enter_orbit(c, v.plant.state.position)
    elif mode is Mode.OFFBOARD:
        here = v.plant.state.position
        assert c.nav_commands.offboard_setpoint(SetpointFrame.LOCAL_NED, here, None, None, c.yaw, None).ok
        each = streamer(SetpointFrame.LOCAL_NED, p=here, yaw=c.yaw, watch=watch)
        r = c.set_mode(mode)
    else:
        r = c.set_mode(mode)
    assert r.ok, r.reason
    run_to(v, v.plant.time + WINDOW, each)
    assert_upright(v, watch, mode in LANDING_MODES, f"{mode} from an orbit", acc_step=mode not in NOT_JERK_LIMITED)


# ================================================== 2. the offboard sweep
# (position, velocity, acceleration): a 50 m position step, 10 m/s (twice MPC_XY_VEL_MAX: limited),
# position with velocity and acceleration feedforward (not consistent with it), acceleration alone
SETPOINTS = {
    "position 50 m": ((50.0, 0.0, -5.0), None, None),
    "velocity 10 m/s": (None, (10.0, 0.0, -3.0), None),
    "position+vel+acc": ((30.0, 10.0, -8.0), (2.0, 0.0, -1.0), (0.5, 0.0, 0.0)),
    "acceleration only": (None, None, (1.5, 0.0, -0.5)),
}
FRAMES = list(SetpointFrame)
OFFBOARD_WINDOW = 4.0  # s: long enough to reach every speed limit (5 m/s at 2 m/s^2 and 8 m/s^3)
AIR_YAW = 0.6  # rad: the heading flown in the air, so that the body frames differ from the local one


@pytest.fixture(scope="module")
def offboard_starts(airframe, hover_snapshot):
    """Armed on the ground, and holding at 2.5 m with the nose at AIR_YAW (from the session's take-off,
    conftest.py: the same 0.2 s on the ground, arming and 6 s of take-off and hold)."""
    ground = SimulatedVehicle(airframe)
    ground.run(0.2)
    assert ground.commander.arm().ok
    v = copy.deepcopy(hover_snapshot)
    assert v.commander.nav_commands.reposition(None, AIR_YAW, None).ok
    v.run(2.0)
    assert v.commander.mode is Mode.HOLD and v.commander.landed is LandedState.IN_AIR
    return {"ground": ground, "air": v}


OFFBOARD_CASES = [
    (start, kind, frame)
    for start in ("air", "ground")
    for kind in SETPOINTS
    for frame in (FRAMES if start == "air" else (SetpointFrame.LOCAL_NED, SetpointFrame.BODY_OFFSET_NED))
]


@pytest.mark.parametrize("start, kind, frame", OFFBOARD_CASES, ids=[f"{s}-{k}-{f.name}" for s, k, f in OFFBOARD_CASES])
def test_offboard_setpoints_fly_within_the_limits(offboard_starts, start, kind, frame):
    v = copy.deepcopy(offboard_starts[start])
    c = v.commander
    p, vel, acc = SETPOINTS[kind]
    watch = Watch()
    each = streamer(frame, p, vel, acc, yaw=0.0 if frame in (SetpointFrame.BODY_OFFSET_NED,) else AIR_YAW, watch=watch)
    run_to(v, v.plant.time + 0.2, each)  # the stream starts before the mode, as MAVSDK does
    assert c.set_mode(Mode.OFFBOARD).ok
    run_to(v, v.plant.time + OFFBOARD_WINDOW, each)
    what = f"{start} {kind} {frame.name}"
    assert_upright(v, watch, what=what, acc_step=False)
    assert_speeds_limited(v, watch, what)
    assert c.mode is Mode.OFFBOARD and c.landed is LandedState.IN_AIR, what  # it flew, from the ground too
    assert -v.plant.state.position[2] > 1.0, what
    assert watch.acc_step <= ACC_STEP_MAX, f"{what}: {watch.summary()}"


# ================================================== 2b. the attitude sweep
# SET_ATTITUDE_TARGET asking for more than the envelope allows: attitudes beyond MPC_TILTMAX_AIR
# (45 deg), upside down, and body rates that would roll past it (up to 360 deg/s per axis, the largest
# accepted), each at the thrust that holds the height at 45 deg of tilt and at full thrust. The tilt
# is clamped to 45 deg (measured peaks: 44.5 deg for the attitudes, upside down included; 41.0 to
# 43.4 deg for the rates, whose integral slows toward the limit), whatever the thrust (the
# desaturation gives up thrust, never roll or pitch).
ATTITUDES = {
    "roll 80 deg": (rot_to_quat(rot_from_euler(math.radians(80.0), 0.0, AIR_YAW)), None),
    "pitch -80 deg": (rot_to_quat(rot_from_euler(0.0, math.radians(-80.0), AIR_YAW)), None),
    "roll 60 pitch 60 deg": (rot_to_quat(rot_from_euler(math.radians(60.0), math.radians(60.0), AIR_YAW)), None),
    "upside down": (rot_to_quat(rot_from_euler(math.pi, 0.0, AIR_YAW)), None),
    "roll rate 90 deg/s": (None, (math.radians(90.0), 0.0, 0.0)),
    "pitch rate -360 deg/s": (None, (0.0, math.radians(-360.0), 0.0)),
    "all rates 300 deg/s": (None, (math.radians(300.0),) * 3),
}
ATTITUDE_CASES = [(kind, thrust) for kind in ATTITUDES for thrust in ("hold 45 deg", "full")]


@pytest.mark.parametrize("kind, thrust", ATTITUDE_CASES, ids=[f"{k}-{t}" for k, t in ATTITUDE_CASES])
def test_attitude_setpoints_beyond_the_limits_stay_within_the_tilt_limit(offboard_starts, kind, thrust):
    v = copy.deepcopy(offboard_starts["air"])
    c = v.commander
    q, rates = ATTITUDES[kind]
    level = c.navigator.hover_thrust / math.cos(math.radians(TILT_MAX))
    thr = level if thrust == "hold 45 deg" else 1.0
    watch = Watch()

    def each(s):
        if int(round(s.plant.time / DT)) % 5 == 0:
            r = s.commander.nav_commands.offboard_attitude(q, rates, None, thr)
            assert r.ok, r.reason
        watch(s)

    run_to(v, v.plant.time + 0.2, each)
    assert c.set_mode(Mode.OFFBOARD).ok
    run_to(v, v.plant.time + 2.0, each)
    assert_upright(v, watch, what=f"attitude {kind} at {thrust} thrust", acc_step=False)  # no reference jerk here
    assert c.mode is Mode.OFFBOARD


# ================================================== 3. the reproductions
# On the old flight controller (before the commander / navigator cut) each of these flipped the
# vehicle or tripped the failure detector; the numbers in the docstrings were measured there.


def hovering(airframe, **overrides) -> SimulatedVehicle:
    v = SimulatedVehicle(airframe, param_overrides=overrides or None)
    v.run(0.2)
    assert v.commander.arm().ok and v.commander.nav_commands.takeoff().ok
    v.run(6.0)
    assert v.commander.mode is Mode.HOLD and v.commander.landed is LandedState.IN_AIR
    return v


def fly_until(v: SimulatedVehicle, condition, timeout: float, each=None) -> None:
    """Fly until ``condition(v)`` (checked every step), at most ``timeout`` s."""
    end = v.plant.time + timeout
    while not condition(v):
        assert v.plant.time < end, "condition not reached"
        v.run(DT, each)


@pytest.fixture(scope="module")
def rtl_climbing(hover_snapshot):
    """Hovering at 2.5 m over home (the session's take-off, conftest.py), then RTL, watched, up to 5.5 m
    (RTL_CONE_ANG 0: the climb to RTL_RETURN_ALT over home too; with PX4's cone it would not climb there)."""
    v = copy.deepcopy(hover_snapshot)
    assert v.commander.mode is Mode.HOLD and v.commander.landed is LandedState.IN_AIR
    v.params.set("RTL_CONE_ANG", 0)
    watch = Watch()
    assert v.commander.set_mode(Mode.RTL).ok
    fly_until(v, lambda s: s.plant.state.position[2] <= -5.5, 5.0, watch)
    return v, watch


@pytest.mark.parametrize("mode", [Mode.HOLD, Mode.LAND, Mode.TAKEOFF], ids=lambda m: m.name)
def test_switch_during_rtl_climb_does_not_flip(rtl_climbing, mode):
    """RTL climbing at 2 m/s from 2.5 m toward RTL_RETURN_ALT (30 m); at 5.5 m, Hold, Land or Takeoff.
    Old code: 168-172 deg of tilt, motors stopped by the failure detector, fell from 5.5 m (measured
    again: 172.9 / 169.6 / 167.6 deg, reference acceleration steps of 15.8 m/s^2)."""
    v, watch = copy.deepcopy(rtl_climbing)
    assert v.plant.state.velocity[2] == pytest.approx(-2.0, abs=0.1)  # climbing at MPC_Z_VEL_MAX_UP
    assert v.commander.set_mode(mode).ok
    run_to(v, v.plant.time + 4.0, watch)
    assert_upright(v, watch, may_land=mode is Mode.LAND, what=f"{mode.name} during RTL's climb")
    assert -v.plant.state.position[2] > 4.0  # caught near where it was (Land descends at 0.7 m/s)


def test_hold_during_takeoff_climb_does_not_flip(airframe):
    """Takeoff climbing at MPC_TKO_SPEED (1.5 m/s); Hold at 1.2 m. Old code: 171.7 deg of tilt, hit the
    ground (reference acceleration step 11.6 m/s^2)."""
    v = SimulatedVehicle(airframe)
    v.run(0.2)
    watch = Watch()
    assert v.commander.arm().ok and v.commander.nav_commands.takeoff().ok
    fly_until(v, lambda s: s.plant.state.position[2] <= -1.2, 4.0, watch)
    assert v.plant.state.velocity[2] < -1.0
    assert v.commander.set_mode(Mode.HOLD).ok
    run_to(v, v.plant.time + 4.0, watch)
    assert_upright(v, watch, what="Hold during the takeoff climb")
    # stopped above 1.2 m. It stops 1.3 m higher, at 2.5 m: from 1.5 m/s the shaper's profile point
    # starts 2 v / omega = 0.75 m ahead, plus v^2 / (2 MPC_ACC_VERT) = 0.56 m of braking
    assert abs(v.plant.state.velocity[2]) < 0.05 and 1.2 < -v.plant.state.position[2] < 2.6


def offboard_from_ground(airframe, p, vel, seconds: float):
    """Armed on the ground, a LOCAL_NED stream at 20 Hz started before OFFBOARD (as MAVSDK's
    offboard.start() needs), then OFFBOARD."""
    v = SimulatedVehicle(airframe)
    v.run(0.2)
    watch = Watch()
    assert v.commander.arm().ok
    each = streamer(SetpointFrame.LOCAL_NED, p, vel, None, yaw=0.0, watch=watch, every=12)
    run_to(v, v.plant.time + 0.2, each)
    assert v.commander.set_mode(Mode.OFFBOARD).ok
    run_to(v, v.plant.time + seconds, each)
    return v, watch


def test_offboard_position_with_velocity_from_the_ground_climbs_to_10_m(airframe):
    """MAVSDK PositionNedYaw(0, 0, -10, 0) with VelocityNedYaw(0, 0, -1, 0). Old code: the failure
    detector tripped 0.6 s after offboard started (178.3 deg of tilt, disarmed on the ground)."""
    v, watch = offboard_from_ground(airframe, (0.0, 0.0, -10.0), (0.0, 0.0, -1.0), 15.0)
    assert_upright(v, watch, what="position (0, 0, -10) + velocity (0, 0, -1)")
    assert_speeds_limited(v, watch, "position (0, 0, -10) + velocity (0, 0, -1)")
    # the velocity is a feedforward on top of the position's pull (k_p = 1/s, PX4's cascade too): a
    # constant 1 m/s up held against a fixed point settles |v_ff| / k_p = 1 m above it, at 11 m
    offset = 1.0 / K_P
    assert -v.plant.state.position[2] == pytest.approx(10.0 + offset, abs=0.1)
    assert v.commander.mode is Mode.OFFBOARD and v.commander.landed is LandedState.IN_AIR


def test_offboard_velocity_only_from_the_ground_lifts_off_and_climbs(airframe):
    """Velocity (0, 0, -2) alone. Old code: never lifted off (0.0 m/s of climb in 5 s), and disarmed itself."""
    v, watch = offboard_from_ground(airframe, None, (0.0, 0.0, -2.0), 5.0)
    assert_upright(v, watch, what="velocity (0, 0, -2)")
    assert_speeds_limited(v, watch, "velocity (0, 0, -2)")
    assert v.plant.state.velocity[2] == pytest.approx(-2.0, abs=0.1) and -v.plant.state.position[2] > 5.0


# ================================================== 4. saturation
AGGRESSIVE = {
    "MPC_ACC_HOR": 10.0,
    "MPC_ACC_VERT": 10.0,
    "MPC_JERK_MAX": 50.0,
    "MPC_Z_VEL_MAX_UP": 8.0,
    "MPC_XY_VEL_MAX": 15.0,
}  # the largest limits an operator may set (params.py ranges)
TILT_ERROR_MAX = 45.0  # deg: body z from the desired b3 = A / |A|


class SaturationWatch(Watch):
    """Also: steps with each actuator saturated, steps limited by the envelope, the largest angle
    between the body z axis and the desired one, and every control step where chi moved although
    the step before had frozen it."""

    def __init__(self):
        super().__init__()
        self.saturated = [0, 0, 0, 0]  # rotors 1-3, servo
        self.limited = 0
        self.frozen = 0
        self.tilt_error = 0.0
        self.chi_moved_while_frozen = []
        self._out = None

    def __call__(self, v: SimulatedVehicle) -> None:
        super().__call__(v)
        out = v.stack.control  # the output of the last control step (one per plant step at 250 Hz)
        if out is None or out is self._out:
            return
        prev, self._out = self._out, out
        for i, s in enumerate(out.allocation.saturated):
            self.saturated[i] += s
        self.limited += out.limited
        self.frozen += out.integrator_frozen
        assert out.integrator_frozen == (out.allocation.any_saturated or out.limited)
        w, x, y, z = v.plant.state.quaternion  # body z in NED: the third column of R
        bz = (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))
        Rd = out.R_d
        c = bz[0] * Rd[0][2] + bz[1] * Rd[1][2] + bz[2] * Rd[2][2]
        self.tilt_error = max(self.tilt_error, math.degrees(math.acos(max(-1.0, min(1.0, c)))))
        if prev is not None and prev.integrator_frozen and out.chi != prev.chi:
            self.chi_moved_while_frozen.append((v.plant.time, prev.chi, out.chi))

    def summary(self) -> str:
        return (
            super().summary() + f", saturated steps {self.saturated} (rotors, servo), limited {self.limited},"
            f" tilt error {self.tilt_error:.1f} deg"
        )


SATURATING = {
    # a yaw rate of 360 deg/s (far beyond the tail servo's authority) with a 20 m position step
    # (MPC_YAWRAUTO_MAX raised to 360 deg/s: with its 45 deg/s default nothing saturates)
    "yaw rate 360 deg/s + 20 m step": ({"MPC_YAWRAUTO_MAX": 360.0}, (20.0, 0.0, -5.0), None, None, 2.0 * math.pi),
    # the operator's largest acceleration limits and an acceleration feedforward of 12.8 m/s^2
    "acceleration 12.8 m/s^2": (AGGRESSIVE, None, None, (8.0, 0.0, -10.0), None),
    # both
    "acceleration 14 m/s^2 + yaw rate 360 deg/s": (
        {**AGGRESSIVE, "MPC_YAWRAUTO_MAX": 360.0},
        None,
        None,
        (10.0, 0.0, -10.0),
        2.0 * math.pi,
    ),
}


@pytest.mark.parametrize("case", list(SATURATING))
def test_saturating_commands_keep_the_vehicle_upright_and_chi_frozen(airframe, case):
    params, p, vel, acc, yaw_rate = SATURATING[case]
    v = hovering(airframe, **params)
    c = v.commander
    watch = SaturationWatch()
    assert c.nav_commands.offboard_setpoint(SetpointFrame.LOCAL_NED, p, vel, acc, None, yaw_rate).ok
    assert c.set_mode(Mode.OFFBOARD).ok
    run_to(v, v.plant.time + 5.0, streamer(SetpointFrame.LOCAL_NED, p, vel, acc, None, yaw_rate, watch=watch))
    what = f"{case}: {watch.summary()}"
    assert sum(watch.saturated) > 0 and watch.frozen > 0, what  # the case does saturate
    assert not watch.chi_moved_while_frozen, f"{what}: {watch.chi_moved_while_frozen[:3]}"
    assert watch.tilt_error < TILT_ERROR_MAX, what
    assert_upright(v, watch, what=case)


# ================================================== 5. missions flown through corners
# A waypoint with no hold time is flown through at PX4's corner speed (autopilot/motion_planning/auto_trajectory.py):
# the velocity turns at the corner through the jerk-limited tracker (MPC_ACC_HOR, MPC_JERK_AUTO).
# Every turn from shallow to nearly back on itself, at this vehicle's cruise speed, at PX4's 5 m/s and
# at 10 m/s with the operator's largest horizontal acceleration: the peak tilt within MPC_TILTMAX_AIR.
CORNER_TURNS = (30.0, 90.0, 135.0, 175.0)  # deg turned at the waypoint flown through
CORNER_SETTINGS = {
    "cruise 3 m/s": {},
    "cruise 5 m/s": {"MPC_XY_CRUISE": 5.0},
    "cruise 10 m/s, MPC_ACC_HOR 5": {
        "MPC_XY_CRUISE": 10.0,
        "MPC_XY_VEL_MAX": 12.0,
        "MPC_ACC_HOR": 5.0,
        "MPC_JERK_AUTO": 20.0,
        "MPC_JERK_MAX": 20.0,
    },  # 10 m/s within the 20 m legs
}
CORNER_LEG = 20.0  # m


@pytest.mark.parametrize("setting", list(CORNER_SETTINGS))
@pytest.mark.parametrize("turn", CORNER_TURNS)
def test_corner_flown_through_keeps_the_vehicle_upright(airframe, turn, setting):
    h = math.radians(turn)
    corner = (CORNER_LEG, 0.0, -5.0)
    rows = [(0.0, 0.0, -5.0), corner, (CORNER_LEG * (1.0 + math.cos(h)), CORNER_LEG * math.sin(h), -5.0)]
    store = MissionStore()
    store.replace(
        [
            MissionItem(i, FRAME_LOCAL_NED, NAV_WAYPOINT, int(i == 0), 1, 0.0, 0.0, 0.0, math.nan, x, y, z)
            for i, (x, y, z) in enumerate(rows)
        ]
    )
    v = SimulatedVehicle(airframe, param_overrides=CORNER_SETTINGS[setting], mission_store=store)
    v.run(0.2)
    assert v.commander.set_mode(Mode.MISSION).ok and v.commander.arm().ok
    watch = Watch()
    slowest = [math.inf]

    def each(v):
        watch(v)
        st = v.plant.state
        if math.dist(st.position, corner) < 2.0:
            slowest[0] = min(slowest[0], math.hypot(*st.velocity[:2]))

    # flown until the mission is complete, stopped at its last waypoint (measured: 15.1 to 15.8 s at 10 m/s,
    # 22.4 to 26.3 s at 3 m/s; at most 60 s), then WINDOW s of the hold there
    while v.commander.plans.mission_state() != "complete" and v.plant.time < 60.0:
        run_to(v, v.plant.time + 0.1, each)
    run_to(v, v.plant.time + WINDOW, each)
    what = f"turn {turn:g} deg, {setting}: {watch.summary()}, slowest at the corner {slowest[0]:.2f} m/s"
    assert v.commander.plans.mission_state() == "complete", what
    assert slowest[0] > (0.1 if turn < 175.0 else 0.0), what  # flown through, not stopped
    assert watch.tilt < v.params["MPC_TILTMAX_AIR"], what
    assert_upright(v, watch, what=what)
    assert_speeds_limited(v, watch, what)
