"""The plant process over loopback UDP, driven by a scripted fake autopilot;
plus the pure parts it is built from (geodesy, ISA barometer, sensors, step core).

Expected numbers are computed here independently (the ISA barometric formula
in its molar form, ISA table values, pymap3d), not taken from the code.
"""

import math
import random
import signal
import socket
import struct
import subprocess
import sys
import time

import pymap3d
import pytest
from pymavlink.generator.mavcrc import x25crc

from trisitl_foundation import hil
from trisitl_foundation.geodesy import LocalFrame, geodetic_to_ned, local_frame, ned_to_geodetic
from trisitl_foundation.hil import DEFAULT_HOME
from trisitl_foundation.mavlink_io import UdpLink, mavlink

from sitl_plant.bridge import EPOCH_USEC, RESEND_MIN_S, RESEND_SILENT_S, RESEND_STEPS, SILENCE_S, PlantCore
from sitl_plant.dynamics import PlantOutputs, RigidBodyState
from sitl_plant.sensors import MAG_FIELD_ZURICH_NED, SensorModel, isa_altitude, isa_pressure, isa_temperature

pytestmark = pytest.mark.timeout(30)

SENSOR_BITS = hil.FIELDS_ACCEL | hil.FIELDS_GYRO | hil.FIELDS_MAG | hil.FIELDS_BARO
ZEROS = [0.0] * 16
# Rotor 1 at full speed and rotors 2, 3 at 1/sqrt(2) of it: f1 = f2 + f3, so with
# l1 = l2 the pitch torques cancel and the vehicle climbs straight up (spinning in
# yaw). All three at full speed would climb too, but flip over within 0.15 s.
CLIMB = [1.0, math.sqrt(0.5), math.sqrt(0.5), 0.0] + [0.0] * 12


def isa_hpa(h):
    """ISA troposphere, molar form: p0 (1 - L h / T0) ^ (g0 M / (R L)), in hPa."""
    g0, M, R, L, T0 = 9.80665, 0.0289644, 8.3144598, 0.0065, 288.15
    return 1013.25 * (1.0 - L * h / T0) ** (g0 * M / (R * L))


# ------------------------------------------------------------------ geodesy
def test_geodesy_matches_pymap3d_within_1mm_inside_1km():
    rng = random.Random(7)
    for home in (DEFAULT_HOME, (0.0, 0.0, 0.0), (-33.86, 151.21, 40.0), (78.22, 15.65, 5.0), (10.0, 179.999, 2000.0)):
        for _ in range(300):
            n, e, d = rng.uniform(-1000, 1000), rng.uniform(-1000, 1000), rng.uniform(-500, 50)
            lat, lon, alt = ned_to_geodetic(home, n, e, d)
            rlat, rlon, ralt = (float(v) for v in pymap3d.ned2geodetic(n, e, d, *home))
            err = pymap3d.geodetic2ned(lat, lon, alt, rlat, rlon, ralt)  # metres between the two answers
            assert math.sqrt(sum(float(c) ** 2 for c in err)) < 1e-3
            ref = [float(v) for v in pymap3d.geodetic2ned(rlat, rlon, ralt, *home)]
            assert math.dist(geodetic_to_ned(home, rlat, rlon, ralt), ref) < 1e-3


def test_geodesy_round_trip_far_and_high():
    rng = random.Random(8)
    for _ in range(500):
        ned = (rng.uniform(-50e3, 50e3), rng.uniform(-50e3, 50e3), rng.uniform(-10e3, 100.0))
        back = geodetic_to_ned(DEFAULT_HOME, *ned_to_geodetic(DEFAULT_HOME, *ned))
        assert math.dist(back, ned) < 1e-6


def test_geodesy_home_is_origin_and_axes_point_right():
    lat, lon, alt = ned_to_geodetic(DEFAULT_HOME, 0.0, 0.0, 0.0)
    assert (lat, lon) == pytest.approx(DEFAULT_HOME[:2], abs=1e-12) and alt == pytest.approx(488.0, abs=1e-6)
    lat_n, lon_n, _ = ned_to_geodetic(DEFAULT_HOME, 100.0, 0.0, 0.0)
    lat_e, lon_e, _ = ned_to_geodetic(DEFAULT_HOME, 0.0, 100.0, 0.0)
    _, _, alt_up = ned_to_geodetic(DEFAULT_HOME, 0.0, 0.0, -10.0)
    assert lat_n > DEFAULT_HOME[0] and lon_e > DEFAULT_HOME[1] and alt_up == pytest.approx(498.0, abs=1e-6)
    assert local_frame(DEFAULT_HOME) is local_frame(DEFAULT_HOME)
    with pytest.raises(ValueError):
        LocalFrame((90.0, 0.0, 0.0))


def test_geodesy_is_fast_enough_for_250_hz():
    f = local_frame(DEFAULT_HOME)
    n = 5000
    t0 = time.perf_counter()
    for i in range(n):
        f.to_geodetic(1.0 * i, 2.0, -3.0)
        geodetic_to_ned(DEFAULT_HOME, 47.3978, 8.5456, 490.0)
    assert (time.perf_counter() - t0) / n < 30e-6  # about 2 us here; pymap3d.ned2geodetic is about 90 us


# ---------------------------------------------------------------- barometer
def test_isa_pressure_against_standard_values():
    assert isa_pressure(0.0) == pytest.approx(101325.0)
    assert isa_pressure(488.0) / 100.0 == pytest.approx(isa_hpa(488.0), abs=0.01)  # 955.98 hPa
    assert isa_pressure(11000.0) == pytest.approx(22632.1, abs=1.0)  # ISA table
    assert isa_pressure(20000.0) == pytest.approx(5474.9, abs=1.0)  # ISA table, isothermal layer
    assert isa_temperature(0.0) == pytest.approx(288.15) and isa_temperature(15000.0) == pytest.approx(216.65)
    for h in (-300.0, 0.0, 488.0, 5000.0, 10999.0, 11001.0, 18000.0):
        assert isa_altitude(isa_pressure(h)) == pytest.approx(h, abs=1e-6)


# ------------------------------------------------------------------ sensors
def _outputs(position=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0), yaw=0.0):
    q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    c, s = math.cos(yaw), math.sin(yaw)
    R = ((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))
    st = RigidBodyState(position, velocity, q, (0.0, 0.0, 0.0))
    return PlantOutputs(0.0, st, R, (0.0, 0.0, 0.0), (0.0, 0.0, -9.81), True, (0.0, 0.0, 0.0), 0.0)


def test_sensor_model_ideal_readings():
    sm = SensorModel(seed=3)
    out = _outputs(yaw=math.pi / 2)  # nose east: body x = east, body y = south
    bn, be, bd = MAG_FIELD_ZURICH_NED
    assert sm.mag(out) == pytest.approx((be, -bn, bd), abs=1e-12)
    (acc, gyro) = sm.imu(out)
    assert acc == (0.0, 0.0, -9.81) and gyro == (0.0, 0.0, 0.0)
    p, t, palt = sm.baro(_outputs(position=(0.0, 0.0, -12.0)))
    assert p == pytest.approx(isa_hpa(500.0), abs=0.01) and palt == pytest.approx(500.0, abs=1e-6)
    assert t == pytest.approx(15.0 - 0.0065 * 500.0, abs=1e-9)
    fix = sm.gps(_outputs(velocity=(0.0, 3.0, -1.0)))
    assert (fix.lat, fix.lon, fix.alt) == (473_977_420, 85_455_940, 488_000)
    assert (fix.vn, fix.ve, fix.vd, fix.vel, fix.cog) == (0, 300, -100, 300, 9000)
    assert (fix.fix_type, fix.satellites_visible) == (3, 10)
    assert sm.gps(_outputs(velocity=(-1.0, -1e-3, 0.0))).cog == 18006  # just west of south, in 0..35999
    assert sm.gps(_outputs()).cog == 0


def test_plant_core_clock_gps_rate_and_nan_controls(airframe):
    core = PlantCore(airframe, rate=250.0, gps_rate=10.0)
    types, times = [], []
    for _ in range(60):
        msgs = core.messages()
        types.append([m.get_type() for m in msgs])
        times.append(msgs[-1].time_usec)
        core.apply_controls([math.nan] * 16)
        core.advance()
    assert times[0] == EPOCH_USEC and all(b - a == 4000 for a, b in zip(times, times[1:]))
    gps_steps = [i for i, t in enumerate(types) if t[0] == "HIL_GPS"]
    assert gps_steps == [0, 25, 50]
    assert all(t[-2:] == ["HIL_STATE_QUATERNION", "HIL_SENSOR"] for t in types)
    assert core.plant.on_ground and all(math.isfinite(v) for v in core.plant.state.position)


# ------------------------------------------------------- the plant process
def _free_instance():
    for _ in range(50):
        inst = 40 + random.randrange(150)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("127.0.0.1", hil.PLANT_PORT_BASE + inst))
            return inst
        except OSError:
            continue
        finally:
            s.close()
    pytest.skip("no free plant port")


class FakeAutopilot:
    """A scripted autopilot: heartbeat, then answers HIL_SENSOR as told. Every wait has a timeout."""

    def __init__(self, port):
        self.link = UdpLink(("127.0.0.1", 0), ("127.0.0.1", port), 1, 1, remember_peers=False)
        self.plant = ("127.0.0.1", port)
        self.sensors = []  # every HIL_SENSOR received, in order
        self.other = []  # everything else
        self.last = None  # newest HIL_SENSOR

    def _take(self):
        got = 0
        for m, _ in self.link.poll():
            if m.get_type() == "HIL_SENSOR":
                self.sensors.append(m)
                self.last = m
                got += 1
            else:
                self.other.append(m)
        return got

    def collect(self, seconds):
        end = time.monotonic() + seconds
        while (rest := end - time.monotonic()) > 0:
            if self.link.wait(min(rest, 0.05)):
                self._take()

    def hello(self, timeout=30.0, before=None):  # the plant process starting on a loaded machine
        """Heartbeats until the plant streams (it learns our address from them); ``before()`` runs before each."""
        end = time.monotonic() + timeout
        hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_TRICOPTER, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0, 3)
        while self.last is None:
            assert time.monotonic() < end, "plant never sent HIL_SENSOR"
            if before is not None:
                before()
            self.link.send(hb, self.plant)
            if self.link.wait(0.1):
                self._take()

    def answer(self, controls=ZEROS, stamp=None):
        ts = self.last.time_usec if stamp is None else stamp
        self.link.send(mavlink.MAVLink_hil_actuator_controls_message(ts, controls, 129, 1), self.plant)

    def step(self, controls=ZEROS, timeout=2.0):
        """Answer the newest HIL_SENSOR; return the next one (lockstep: exactly one arrives) once its ground truth
        (HIL_STATE_QUATERNION, in the datagram the plant sends after the sample) has come too."""
        before = self.last.time_usec
        self.answer(controls)
        end = time.monotonic() + timeout
        while self.last.time_usec <= before or (self.state() is None or self.state().time_usec != self.last.time_usec):
            assert time.monotonic() < end, f"no HIL_SENSOR and its truth after the answer to t={before}"
            if self.link.wait(0.05):
                self._take()
        return self.last

    def lock(self, timeout=5.0):
        """Enter lockstep from free-run and settle on the HIL_SENSOR the plant now waits on.

        An answer that crosses a newer free-run HIL_SENSOR on the wire is stale once the
        plant has locked before (it waits for a current one), so retry with the newest."""
        if self.last is None:
            self.hello()
        end = time.monotonic() + timeout
        while True:
            assert time.monotonic() < end, "plant never locked"
            n = len(self.sensors)
            self.answer()
            self.collect(0.08)
            if len({m.time_usec for m in self.sensors[n:]}) <= 1:  # free-run would have sent ~20 steps
                return

    def state(self):
        gt = [m for m in self.other if m.get_type() == "HIL_STATE_QUATERNION"]
        return gt[-1] if gt else None

    def close(self):
        self.link.close()


class PlantProcess:
    def __init__(self, *args):
        self.instance = _free_instance()
        self.port = hil.PLANT_PORT_BASE + self.instance
        cmd = [
            sys.executable,
            "-c",
            "import sys; from sitl_plant.bridge import main; sys.exit(main(sys.argv[1:]))",
            "--instance",
            str(self.instance),
            *args,
        ]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.ap = FakeAutopilot(self.port)

    def stop(self, sig=signal.SIGTERM, timeout=5.0):
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            out, err = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate(timeout=5.0)
            pytest.fail(f"plant did not stop on {sig!r}: {err}")
        return self.proc.returncode, out, err

    def alive(self):
        return self.proc.poll() is None


@pytest.fixture
def plant_proc():
    made = []

    def start(*args):
        p = PlantProcess(*args)
        made.append(p)
        return p

    yield start
    for p in made:
        p.ap.close()
        if p.proc.poll() is None:
            p.proc.kill()
            p.proc.communicate(timeout=5.0)


@pytest.mark.sitl
def test_free_run_sends_sensors_gps_and_ground_truth_at_rest(plant_proc):
    p = plant_proc()
    ap = p.ap
    ap.hello()
    ap.collect(0.35)  # free-running at real time: ~90 steps, ~4 GPS fixes
    assert len(ap.sensors) > 20
    for m in ap.sensors:
        assert m.fields_updated == SENSOR_BITS
        assert (m.time_usec - EPOCH_USEC) % 4000 == 0
        assert (m.xacc, m.yacc) == pytest.approx((0.0, 0.0), abs=1e-6) and m.zacc == pytest.approx(-9.81, abs=1e-4)
        assert (m.xgyro, m.ygyro, m.zgyro) == (0.0, 0.0, 0.0)
        assert m.abs_pressure == pytest.approx(isa_hpa(488.0), abs=0.01)  # 955.98 hPa
        assert m.pressure_alt == pytest.approx(488.0, abs=1e-3)
        assert m.temperature == pytest.approx(15.0 - 0.0065 * 488.0, abs=1e-3)
        assert (m.xmag, m.ymag, m.zmag) == pytest.approx(MAG_FIELD_ZURICH_NED, abs=1e-5)  # level, nose north
    assert all(b.time_usec - a.time_usec == 4000 for a, b in zip(ap.sensors, ap.sensors[1:]))
    gps = [m for m in ap.other if m.get_type() == "HIL_GPS"]
    assert len(gps) >= 2
    for g in gps:
        assert (g.lat, g.lon, g.alt) == (round(DEFAULT_HOME[0] * 1e7), round(DEFAULT_HOME[1] * 1e7), 488000)
        assert (g.fix_type, g.satellites_visible, g.vn, g.ve, g.vd, g.vel) == (3, 10, 0, 0, 0, 0)
        assert (g.time_usec - EPOCH_USEC) % 100000 == 0
    gt = ap.state()
    assert gt is not None
    assert tuple(gt.attitude_quaternion) == pytest.approx((1.0, 0.0, 0.0, 0.0))
    assert (gt.lat, gt.lon, gt.alt, gt.vx, gt.vy, gt.vz) == (473977420, 85455940, 488000, 0, 0, 0)
    assert p.alive()
    rc, out, _ = p.stop()
    assert rc == 0 and "simulated" in out


@pytest.mark.sitl
def test_home_and_rate_options(plant_proc):
    # "--home=...": with a space argparse would take "-33.86,..." for an option
    p = plant_proc("--home=-33.86,151.21,100", "--rate", "100", "--gps-rate", "5")
    ap = p.ap
    ap.hello()
    ap.collect(0.6)
    assert all(b.time_usec - a.time_usec == 10000 for a, b in zip(ap.sensors, ap.sensors[1:]))
    assert ap.last.abs_pressure == pytest.approx(isa_hpa(100.0), abs=0.01)
    gps = [m for m in ap.other if m.get_type() == "HIL_GPS"]
    assert gps and all((g.lat, g.lon, g.alt) == (-338600000, 1512100000, 100000) for g in gps)
    assert all((g.time_usec - EPOCH_USEC) % 200000 == 0 for g in gps)
    assert p.stop()[0] == 0


@pytest.mark.sitl
def test_lockstep_waits_for_answers_and_holds_when_silent(plant_proc):
    p = plant_proc()
    ap = p.ap
    ap.lock()
    waiting = ap.last.time_usec
    n = len(ap.sensors)
    ap.collect(0.5)  # no answer: the plant must not advance (well inside its 1 s silence timeout), only re-send
    assert len(ap.sensors) > n and all(m.time_usec == waiting for m in ap.sensors[n:])
    for _ in range(100):  # each answer releases exactly one step of 4000 us
        prev = ap.last.time_usec
        assert ap.step().time_usec == prev + 4000
    ap.collect(0.05)
    waiting = waiting + 100 * 4000
    assert ap.last.time_usec == waiting
    # silence > 1 s: the plant keeps the lockstep and re-sends the same step: after RESEND_STEPS steps of wall
    # time for the first second, then every RESEND_SILENT_S
    n = len(ap.sensors)
    ap.collect(2.5)
    resent = ap.sensors[n:]
    most = SILENCE_S / max(RESEND_STEPS * 0.004, RESEND_MIN_S) + 1.5 / RESEND_SILENT_S + 1
    assert 6 <= len(resent) <= most and all(m.time_usec == waiting for m in resent)
    assert ap.step().time_usec == waiting + 4000  # an answer to the re-sent step releases it
    assert all(b.time_usec - a.time_usec in (0, 4000) for a, b in zip(ap.sensors, ap.sensors[1:]))
    rc, out, err = p.stop()
    assert rc == 0
    assert err.count("autopilot silent for 1 s") == 1 and "holding lockstep" in err
    assert "lockstep resumed" in err


@pytest.mark.sitl
def test_stale_answers_do_not_release_a_step(plant_proc):
    p = plant_proc()
    ap = p.ap
    ap.lock()
    waiting = ap.last.time_usec
    ap.answer(stamp=waiting - 4000)  # an answer to an older HIL_SENSOR
    ap.collect(0.3)
    assert ap.last.time_usec == waiting
    assert ap.step().time_usec == waiting + 4000
    rc, out, _ = p.stop()
    assert rc == 0 and "1 stale answers" in out and "0 time jumps refused" in out


@pytest.mark.sitl
def test_full_throttle_climbs(plant_proc):
    p = plant_proc("--speed", "max")
    ap = p.ap
    ap.lock()
    ap.step()
    alt0 = ap.state().alt
    for _ in range(150):  # 0.6 s
        ap.step(CLIMB)
    ap.collect(0.05)
    gt = ap.state()
    assert gt.alt - alt0 > 1000  # mm: > 1 m (about 1.8 m expected: 24 N against 11 N, 30 ms motor lag)
    assert gt.vz < -200  # cm/s, climbing (NED down negative)
    assert ap.last.zacc < -9.81 - 5.0  # the accelerometer feels the thrust
    assert p.stop()[0] == 0


@pytest.mark.sitl
def test_lockstep_is_deterministic_from_the_lock(plant_proc):
    """Same answers after the lock -> bit-identical sensors and truth, whenever the lock happened."""
    runs = []
    for wait in (0.0, 0.37):
        p = plant_proc("--speed", "max")
        ap = p.ap
        ap.hello()
        ap.collect(wait)  # free-run for a different time before locking
        ap.lock()
        t0 = ap.last.time_usec
        rows = []
        for k in range(120):
            s = ap.step([min(1.0, k / 60.0), 0.5 + k / 400.0, 0.6, math.sin(k / 9.0)] + [0.0] * 12)
            gt = ap.state()
            assert gt.time_usec == s.time_usec  # the sample's own truth
            rows.append(
                (
                    s.time_usec - t0,
                    s.xacc,
                    s.yacc,
                    s.zacc,
                    s.xgyro,
                    s.ygyro,
                    s.zgyro,
                    s.xmag,
                    s.abs_pressure,
                    gt.lat,
                    gt.lon,
                    gt.alt,
                    *gt.attitude_quaternion,
                )
            )
        assert p.stop()[0] == 0
        runs.append(rows)
    assert runs[0] == runs[1]
    assert runs[0][-1][11] > runs[0][0][11]  # it did fly


@pytest.mark.sitl
def test_garbage_does_not_crash_the_plant(plant_proc):
    p = plant_proc()
    ap = p.ap
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    stranger.setblocking(False)
    try:
        # garbage first, from another socket, while the plant starts: it must not become the peer
        ap.hello(before=lambda: stranger.sendto(b"\xfe\x09garbage before any autopilot", ("127.0.0.1", p.port)))
        ap.lock()
        good = mavlink.MAVLink_hil_actuator_controls_message(ap.last.time_usec, ZEROS, 129, 1).pack(ap.link.mav)
        payload = bytes(range(20))
        msgid = 0xABCDE  # no such message
        hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 1, 1, msgid & 0xFFFF, msgid >> 16)
        crc = x25crc(hdr[1:] + payload)
        crc.accumulate(bytes([0]))
        unknown = hdr + payload + struct.pack("<H", crc.crc)
        rng = random.Random(5)
        junk = [
            b"",
            b"\x00",
            good[:7],
            good[:-1],
            good[:-2] + b"\x00\x00",
            unknown,
            bytes(rng.randrange(256) for _ in range(300)),
            b"\xfd" * 1000,
            bytes(60000),
        ]
        for j in junk:
            ap.link.sock.sendto(j, ("127.0.0.1", p.port))
            stranger.sendto(j, ("127.0.0.1", p.port))
        # a known message whose own "id" field equals HIL_ACTUATOR_CONTROLS' message id (93)
        ap.link.send(mavlink.MAVLink_battery_status_message(93, 0, 0, 0, [0] * 10, 0, 0, 0, 0), ("127.0.0.1", p.port))
        ap.collect(0.2)
        assert p.alive()
        with pytest.raises(BlockingIOError):
            stranger.recv(65535)  # the plant never talked to the stranger
        waiting = ap.last.time_usec
        for _ in range(20):  # still in lockstep, still answering
            assert ap.step().time_usec > waiting
            waiting = ap.last.time_usec
    finally:
        stranger.close()
    rc, out, _ = p.stop()
    assert rc == 0
    dropped = int(out.split(" datagrams dropped")[0].rsplit(" ", 1)[1])
    unknown = int(out.split(" unknown messages ignored")[0].rsplit(" ", 1)[1])
    # each junk datagram is dropped, or parses as an unknown id (b"\xfd" * 1000 reads as id 0xfdfdfd)
    assert unknown >= 2 and dropped + unknown >= 2 * len(junk)


@pytest.mark.sitl
def test_nan_and_inf_controls_keep_the_state_finite(plant_proc):
    p = plant_proc("--speed", "max")
    ap = p.ap
    ap.lock()
    bad = [math.nan] * 16
    for _ in range(50):
        ap.step(bad)
    for controls in ([math.inf, -math.inf, math.nan, math.inf] + [math.nan] * 12, [math.inf] * 16, CLIMB, bad):
        for _ in range(40):
            s = ap.step(controls)
            assert all(
                math.isfinite(v)
                for v in (
                    s.xacc,
                    s.yacc,
                    s.zacc,
                    s.xgyro,
                    s.ygyro,
                    s.zgyro,
                    s.xmag,
                    s.ymag,
                    s.zmag,
                    s.abs_pressure,
                    s.pressure_alt,
                )
            )
    ap.collect(0.05)
    gts = [m for m in ap.other if m.get_type() == "HIL_STATE_QUATERNION"]
    assert len(gts) > 200
    for gt in gts:
        assert all(math.isfinite(v) for v in (*gt.attitude_quaternion, gt.rollspeed, gt.pitchspeed, gt.yawspeed))
    assert p.alive() and p.stop()[0] == 0


@pytest.mark.sitl
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_clean_exit_on_signals_while_spinning_in_lockstep(plant_proc, sig):
    p = plant_proc("--speed", "max")
    p.ap.lock()  # the plant now spins on its socket waiting for an answer
    t0 = time.monotonic()
    rc, out, err = p.stop(sig)
    assert rc == 0 and time.monotonic() - t0 < 2.0
    assert "simulated in" in out and "Traceback" not in err


@pytest.mark.sitl
def test_duration_stops_and_quiet_prints_nothing(plant_proc):
    """The clock holds until an autopilot is heard; then S simulated seconds and the plant stops."""
    p = plant_proc("--duration", "0.3")
    p.ap.collect(0.3)
    assert p.ap.last is None and p.alive()  # nobody heard: nothing sent, nothing simulated
    p.ap.hello()
    out, _ = p.proc.communicate(timeout=10.0)
    assert p.proc.returncode == 0 and "0.300 s simulated" in out
    q = plant_proc("--duration", "0.1", "--quiet")
    q.ap.hello()
    out, err = q.proc.communicate(timeout=10.0)
    assert q.proc.returncode == 0 and out == "" and err == ""


@pytest.mark.sitl
def test_a_paired_plant_refuses_other_senders_and_time_jumps(plant_proc):
    """Once an autopilot has answered, the stream stays with it: another sender's HEARTBEAT does not take
    it and its controls are not flown; an answer stamped ahead of the step does not release it."""
    p = plant_proc("--speed", "max")
    ap = p.ap
    ap.lock()
    for _ in range(5):
        ap.step()
    waiting, n = ap.last.time_usec, len(ap.sensors)
    stranger = FakeAutopilot(p.port)
    try:
        hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_TRICOPTER, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0, 3)
        for _ in range(10):
            stranger.link.send(hb, stranger.plant)
            stranger.link.send(
                mavlink.MAVLink_hil_actuator_controls_message(ap.last.time_usec, CLIMB, 129, 1), stranger.plant
            )
        stranger.collect(0.2)
        assert stranger.last is None  # nothing came its way
        ap.collect(0.05)
        assert all(m.time_usec == waiting for m in ap.sensors[n:])  # re-sent to us, not released
        ap.answer(stamp=waiting + 1000 * 10**6)  # +1000 s: not an answer to this step
        ap.collect(0.1)
        assert ap.last.time_usec == waiting
        alt0 = ap.state().alt
        for _ in range(50):
            assert ap.step().time_usec > waiting  # the paired autopilot's zeros are what flies
        ap.collect(0.05)
        assert ap.state().alt <= alt0  # on the ground: the stranger's climb was never applied
    finally:
        stranger.close()
    rc, out, _ = p.stop()
    assert rc == 0 and "1 time jumps refused, 20 foreign datagrams refused" in out


@pytest.mark.sitl
@pytest.mark.parametrize("pinned", [False, True], ids=["first_answer", "pinned"])
def test_a_silent_autopilot_can_be_replaced_unless_pinned(plant_proc, pinned):
    first = FakeAutopilot(0)  # its port known before the plant starts, for --autopilot
    addr = first.link.local
    p = plant_proc("--speed", "max", *(["--autopilot", f"{addr[0]}:{addr[1]}"] if pinned else []))
    first.close()
    ap = p.ap  # the pinned address is another socket: start again on it
    if pinned:
        ap.link.close()
        ap.link = UdpLink(addr, ("127.0.0.1", p.port), 1, 1, remember_peers=False)
    ap.lock()
    waiting = ap.step().time_usec
    ap.collect(1.3)  # silent for more than 1 s: the plant says so
    second = FakeAutopilot(p.port)  # a restarted autopilot: a new port
    try:
        if pinned:
            hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_TRICOPTER, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0, 3)
            for _ in range(5):
                second.link.send(hb, second.plant)
            second.collect(0.6)
            assert second.last is None  # pinned: never
            assert ap.step().time_usec == waiting + 4000
        else:
            second.hello()
            assert second.last.time_usec == waiting  # the step the plant holds
            assert second.step().time_usec == waiting + 4000
    finally:
        second.close()
    rc, _, err = p.stop()
    assert rc == 0 and ("takes over" in err) is not pinned
