"""The HIL link over the wire (docs/sitl.md, "Pairing", "Restarts", "Loss"): the plant and the autopilot
as separate processes, so that a test can be a hostile third process, restart or kill the plant, or put a
lossy relay between them. Every wait has a timeout; nothing asserts wall time."""

from __future__ import annotations

import random
import re
import select
import signal
import socket
import subprocess
import threading
import time

import pytest

from gcs_scripts.vehicle import Vehicle, mavlink
from sitl_helpers import free_instance, free_udp_port
from trisitl_foundation.hil import N_CONTROLS, ports_for
from trisitl.launcher import build_args, commands

pytestmark = pytest.mark.sitl  # real SITL processes over UDP (tests/README.md)

TAKEOFF_ALT = 2.5  # MIS_TAKEOFF_ALT's default
HIL_SENSOR_ID = mavlink.MAVLINK_MSG_ID_HIL_SENSOR
HIL_CONTROLS_ID = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
HIL_TRUTH_ID = mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION


def _msgid(data: bytes) -> int:
    """The id of a datagram's last MAVLink 2 frame's... first frame (enough to tell HIL traffic apart)."""
    return data[7] | data[8] << 8 | data[9] << 16 if len(data) > 10 and data[0] == 0xFD else -1


class Pair:
    """A plant and an autopilot started apart (``trisitl plant`` / ``trisitl autopilot`` with the command
    lines ``trisitl run`` would use), the autopilot's plant link on a known port; a ground station on
    the autopilot's own GCS port."""

    def __init__(self, tmp, speed: str = "max", plant_instance: int | None = None):
        self.tmp = tmp
        self.instance = free_instance()
        args = build_args(
            [
                "--instance",
                str(self.instance),
                "--speed",
                speed,
                "--state-dir",
                str(tmp / "state"),
                "--no-log",
                "--gcs-port",
                "0",
            ]
        )
        self.plant_cmd, self.auto_cmd = commands(args)
        if plant_instance is not None:  # the plant elsewhere: a relay in between (the test's)
            i = self.plant_cmd.index("--instance")
            self.plant_cmd[i + 1] = str(plant_instance)
        self.hil_port = free_udp_port()
        self.auto_cmd += ["--hil-port", str(self.hil_port)]
        self.vehicle = Vehicle(f"udpin:127.0.0.1:{ports_for(self.instance).gcs_own}", timeout=30)
        self.plants: list[subprocess.Popen] = []
        self.auto = None

    def start_plant(self) -> subprocess.Popen:
        k = len(self.plants)
        out, err = (open(self.tmp / f"plant{k}.{s}", "w") for s in ("out", "err"))
        p = subprocess.Popen(self.plant_cmd, stdout=out, stderr=err)
        out.close()
        err.close()
        self.plants.append(p)
        return p

    def start(self) -> Vehicle:
        self.start_plant()
        with open(self.tmp / "autopilot.err", "w") as err:
            self.auto = subprocess.Popen(self.auto_cmd, stderr=err)
        self.vehicle.connect(30, alive=lambda: self.auto.poll() is None)
        self.vehicle.wait_healthy(60)
        return self.vehicle

    def stop_plant(self, sig=signal.SIGTERM) -> tuple[str, str]:
        p = self.plants[-1]
        if p.poll() is None:
            p.send_signal(sig)
        try:
            p.wait(15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)
        k = len(self.plants) - 1
        return (self.tmp / f"plant{k}.out").read_text(), (self.tmp / f"plant{k}.err").read_text()

    def stop(self) -> str:
        self.vehicle.close()
        for p in [*self.plants, self.auto]:
            if p is not None and p.poll() is None:
                p.terminate()
                try:
                    p.wait(15)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(5)
        return (self.tmp / "autopilot.err").read_text()

    def hover(self) -> None:
        v = self.vehicle
        v.arm()
        v.takeoff()
        v.wait_takeoff(60, altitude=TAKEOFF_ALT)

    def wait_text(self, part: str, timeout: float = 30.0) -> str:
        """The first STATUSTEXT that contains ``part`` (a regular expression)."""
        v = self.vehicle

        def said():
            return next((s for s in v.statustexts if re.search(part, s)), None)

        if said() is None:
            v.wait("STATUSTEXT", lambda m: said() is not None, timeout, f"STATUSTEXT {part!r}")
        return said()


@pytest.fixture
def pair(tmp_path):
    made = []

    def make(**kw):
        p = Pair(tmp_path, **kw)
        made.append(p)
        return p

    yield make
    for p in made:
        p.stop()


def _altitudes(v: Vehicle, seconds: float) -> list[float]:
    """Metres above home from every LOCAL_POSITION_NED for ``seconds`` of wall time."""
    home = v.last["HOME_POSITION"]
    out = []
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        m = v.recv("LOCAL_POSITION_NED", min(left, 0.5))
        if m is not None:
            out.append(home.z - m.z)
    return out


def test_a_hostile_process_neither_drops_the_vehicle_nor_jumps_its_clock(pair):
    p = pair()
    v = p.start()
    p.hover()
    plant = ("127.0.0.1", ports_for(p.instance).plant)
    autopilot = ("127.0.0.1", p.hil_port)
    hostile = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    hostile.bind(("127.0.0.1", 0))
    mav = mavlink.MAVLink(None, 1, 1)
    zeros = mavlink.MAVLink_hil_actuator_controls_message(0, [0.0] * N_CONTROLS, 129, 1).pack(mav)
    hello = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_TRICOPTER, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0, 3).pack(
        mav
    )
    sensor = mavlink.MAVLink_hil_sensor_message(
        1000 * 10**6 + 10**6, 0, 0, -9.81, 0, 0, 0, 0.2, 0, 0.4, 955.9, 0, 488, 11.8, 0x1FFF
    ).pack(mav)
    sent = 0
    stop = threading.Event()

    def attack():
        nonlocal sent
        while not stop.is_set() and sent < 400:
            hostile.sendto(hello, plant)  # "I am the autopilot now": the sensor stream must not follow
            hostile.sendto(zeros, plant)  # motors off
            hostile.sendto(sensor, autopilot)  # a frame dated +1000 s
            sent += 1
            time.sleep(0.005)

    t = threading.Thread(target=attack)
    t.start()
    try:
        alts = _altitudes(v, 2.5)
    finally:
        stop.set()
        t.join(10)
        hostile.close()
    assert sent >= 100 and len(alts) > 10
    assert min(alts) > TAKEOFF_ALT - 0.3 and max(alts) < TAKEOFF_ALT + 0.3  # still hovering
    assert v.armed
    # the counters, at most every 10 s of wall time: refused, none of it flown (a re-send or two may show:
    # an answer later than 3 steps on a loaded machine)
    p.wait_text(r"HIL link: \d+ resent, 0 time jumps, [1-9]")
    out, _ = p.stop_plant()
    foreign = int(out.split(" foreign datagrams refused")[0].rsplit(" ", 1)[1])
    assert foreign >= 2 * sent * 0.9  # HEARTBEAT and controls, each (loopback may drop a few under load)
    err = p.stop()
    assert "HIL link: " in err


@pytest.mark.parametrize("in_air", [False, True], ids=["on_ground", "in_air"])
def test_a_restarted_plant_is_a_new_session(pair, in_air):
    p = pair()
    v = p.start()
    if in_air:
        p.hover()
    p.stop_plant()
    p.start_plant()  # its clock starts again: the same vehicle elsewhere, on the ground
    p.wait_text("Simulator restarted: disarmed, estimator and home reset")
    v.wait_disarmed(10)
    for name in ("SYS_STATUS", "HOME_POSITION"):  # healthy again on the new session's messages
        v.last.pop(name, None)
    v.wait_healthy(60)
    p.hover()  # pairs again, arms and flies
    alts = _altitudes(v, 1.0)
    assert alts and abs(alts[-1] - TAKEOFF_ALT) < 0.3
    _, err = p.stop_plant()
    assert "takes over" not in err  # the same autopilot: no new pairing needed on the plant's side
    assert "Simulator restarted" in p.stop()


def test_plant_lost_in_real_time_is_reported_refuses_arming_and_recovers(pair):
    p = pair(speed="1")
    v = p.start()
    p.stop_plant(signal.SIGKILL)
    hb = v.wait("HEARTBEAT", lambda m: m.system_status == mavlink.MAV_STATE_CRITICAL, 10, "a CRITICAL heartbeat")
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    gyro = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    st = v.wait("SYS_STATUS", lambda m: not m.onboard_control_sensors_health & gyro, 10, "SYS_STATUS gyro unhealthy")
    assert st.onboard_control_sensors_present & gyro
    assert not st.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert p.wait_text("Simulator silent")
    ack = v.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, check=False)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    assert p.wait_text("Arming denied: no data from the simulator")
    p.start_plant()  # a plant returns
    p.wait_text("Simulator restarted")
    for name in ("SYS_STATUS", "HOME_POSITION"):
        v.last.pop(name, None)
    v.wait_healthy(60)
    assert v.arm().result == mavlink.MAV_RESULT_ACCEPTED
    v.disarm()


class LossyRelay(threading.Thread):
    """Between the autopilot (which sends to ``listen``) and the plant (at ``plant``): each datagram
    lost with probability ``loss`` each way (seeded). Counts what it lost once lockstep began (the first
    HIL_ACTUATOR_CONTROLS through it)."""

    def __init__(self, listen: int, plant: int, loss: float = 0.1, seed: int = 1):
        super().__init__(daemon=True)
        self.a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.a.bind(("127.0.0.1", listen))
        self.b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.b.bind(("127.0.0.1", 0))
        self.plant = ("127.0.0.1", plant)
        self.loss = loss
        self.rng = random.Random(seed)
        self.autopilot = None
        self.locked = False
        self.lost_up = self.lost_down = self.lost_truth = self.passed = 0
        self.stopping = threading.Event()

    def run(self) -> None:
        rng, a, b = self.rng, self.a, self.b
        while not self.stopping.is_set():
            ready, _, _ = select.select([a, b], [], [], 0.1)
            for s in ready:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                up = s is a
                if up:
                    self.autopilot = addr
                    self.locked = self.locked or _msgid(data) == HIL_CONTROLS_ID
                if rng.random() < self.loss:
                    if self.locked:
                        if up:
                            self.lost_up += 1
                        elif _msgid(data) == HIL_TRUTH_ID:  # a step's ground truth alone: the EKF does not wait
                            self.lost_truth += 1
                        else:
                            self.lost_down += 1
                    continue
                try:
                    if up:
                        b.sendto(data, self.plant)
                    elif self.autopilot is not None:
                        a.sendto(data, self.autopilot)
                    self.passed += 1
                except OSError:
                    pass

    def close(self) -> None:
        self.stopping.set()
        self.join(5)
        self.a.close()
        self.b.close()


def test_ten_percent_loss_each_way_costs_one_re_send_per_lost_datagram(pair, capsys):
    plant_instance = free_instance()
    p = pair(speed="1", plant_instance=plant_instance)
    relay = LossyRelay(ports_for(p.instance).plant, ports_for(plant_instance).plant)
    relay.start()
    try:
        v = p.start()
        v.pump(15.0)  # 15 s of real time on the lossy link
        out, err = p.stop_plant()
        autopilot_err = p.stop()
    finally:
        relay.close()
    lost = relay.lost_up + relay.lost_down
    summary = out.strip().splitlines()[-1]
    resends = int(summary.split(" re-sends,")[0].rsplit(" ", 1)[1])
    repeats = int(autopilot_err.split(" resent,")[-2].rsplit(" ", 1)[1])
    lock = summary.split("(in lockstep ")[1].split(")")[0]  # "S s in W s, Fx"
    with capsys.disabled():
        print(
            f"\n10 % loss each way, real time: lockstep {lock}; lost {relay.lost_down} samples, "
            f"{relay.lost_truth} ground truths and {relay.lost_up} answers, {resends} re-sends, {repeats} answers "
            f"repeated"
        )
    assert lost > 100  # ~0.1 * 2 * 250 Hz * 15 s = 750
    # each lost datagram costs one re-send (a re-send lost too: one more); a few spurious ones (an answer later
    # than 3 steps on a loaded machine) allowed
    assert lost * 0.95 <= resends <= lost * 1.3 + 10
    # a lost answer comes back as the same step, answered again from the autopilot's copy
    assert relay.lost_up * 0.9 <= repeats <= resends
    assert "re-sends since the last report" in err
