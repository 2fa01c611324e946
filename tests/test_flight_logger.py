"""The ULog flight log, in-process: the encoder against pyulog (PX4's reader), and a whole flight of the
flight stack on the plant logged by the node's FlightLogger, read back with pyulog and its CLIs and
checked against the flight it flew (topics, PX4's fields and types, the default profile's rates,
parameters with their defaults, logged strings, info, truth within the estimator's error); SDLOG_MODE,
a kill -9, a dropout, a full disk."""

from __future__ import annotations

import io
import math
import os
import signal
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pyulog = pytest.importorskip("pyulog")
from pyulog import ULog  # noqa: E402

from autopilot.logger.log_topics import PROFILES, TOPICS, selected  # noqa: E402
from autopilot.logger.samplers import Samplers  # noqa: E402
from autopilot.mavlink.ulogger import FlightLogger, log_name  # noqa: E402
from autopilot.system.modes import Mode  # noqa: E402
from trisitl_foundation import ulog  # noqa: E402
from trisitl_foundation.airframe import load_airframe  # noqa: E402
from trisitl.headless import SimulatedVehicle  # noqa: E402

EPOCH_US = 1_766_000_000_000_000  # 2025-12-17 19:33:20 UTC


# ================================================================ the encoder
def test_every_message_kind_reads_back_with_pyulog_and_our_reader():
    ps = ulog.Topic("position_setpoint", [("uint64_t", "timestamp"), ("bool", "valid"), ("double", "lat")])
    trip = ulog.Topic("position_setpoint_triplet", [("uint64_t", "timestamp"), (ps, "previous"), (ps, "current")])
    att = ulog.Topic("vehicle_attitude", [("uint64_t", "timestamp"), ("float[4]", "q"), ("int16_t", "n")])
    b = ulog.header(1000) + ulog.flag_bits() + b"".join(ulog.format_message(t) for t in (ps, trip, att))
    b += ulog.info("sys_name", "PX4") + ulog.info("time_ref_utc", 0) + ulog.info("ver_sw_release", 7, "uint32_t")
    b += ulog.multi_info("notes", "abc") + ulog.multi_info("notes", "def", continued=True)
    b += ulog.parameter("TRI_KX", 2.5, False) + ulog.parameter("SDLOG_MODE", 1, True)
    b += ulog.parameter_default("TRI_KX", 1.5, False, 1) + ulog.parameter_default("SDLOG_MODE", 0, True, 3)
    b += ulog.add_logged(0, 0, "vehicle_attitude") + ulog.add_logged(0, 1, "position_setpoint_triplet")
    for i in range(5):
        b += att.pack(0, 2000 + 1000 * i, 1.0, 0.0, 0.0, 0.5, -i)
        b += trip.pack(1, 2000 + 1000 * i, 1, False, 1.0, 2, True, 47.25)
    b += ulog.logged_string(4, 4500, "Failsafe: position lost") + ulog.sync() + ulog.dropout(12)
    b += ulog.parameter("TRI_KX", 3.0, False)
    b += att.pack(0, 9000, 1.0, 0.0, 0.0, 0.0, 7) + b"\x10\x00D\x00"  # a message cut short by a crash
    u = ULog(io.BytesIO(b))
    d = {x.name: x.data for x in u.data_list}
    assert list(d["vehicle_attitude"]["n"]) == [0, -1, -2, -3, -4, 7]
    assert list(d["vehicle_attitude"]["q[3]"])[:2] == [0.5, 0.5]
    assert list(d["position_setpoint_triplet"]["current.lat"]) == [47.25] * 5
    assert u.msg_info_dict["sys_name"] == "PX4" and u.msg_info_dict["ver_sw_release"] == 7
    assert u.msg_info_multiple_dict["notes"] == [["abc", "def"]]
    assert u.initial_parameters == {"TRI_KX": 2.5, "SDLOG_MODE": 1}
    assert u.get_default_parameters(0) == {"TRI_KX": 1.5, "SDLOG_MODE": 0}
    assert u.get_default_parameters(1) == {"SDLOG_MODE": 0}
    assert u.changed_parameters == [(6000, "TRI_KX", 3.0)]
    m = u.logged_messages[0]
    assert (m.timestamp, m.log_level_str(), m.message) == (4500, "WARNING", "Failsafe: position lost")
    assert [x.duration for x in u.dropouts] == [12]
    r = ulog.read(b)  # the foundation's reader (what trisitl plot uses) agrees
    assert r.data["vehicle_attitude"]["n"] == [0, -1, -2, -3, -4, 7]
    assert r.data["position_setpoint_triplet"]["current.lat"] == [47.25] * 5
    assert r.messages == [(4500, 4, "Failsafe: position lost")] and r.changed_params == [(6000, "TRI_KX", 3.0)]
    assert r.dropouts == [12] and r.info["notes"] == "abcdef" and r.params["TRI_KX"] == 2.5


def test_profiles_union_keeps_the_last_sets_interval():
    assert selected(1)["vehicle_attitude"] == 50 and "tri_controller_status" in selected(1)
    high = selected(1 | 16)
    assert high["vehicle_attitude"] == 0 and high["vehicle_local_position"] == 100
    assert selected(0) == {} and selected(4) == {}  # thermal calibration: nothing this vehicle has
    assert set(PROFILES[0]) <= set(TOPICS)


# ================================================================ one flight
class _Flight:
    """Arm, take off, hold, a parameter change, land; the logger after every sample, flushed each second."""

    def __init__(self, root: Path, mode: int = 0, profile: int = 1):
        af = load_airframe(None)
        self.v = v = SimulatedVehicle(
            af, estimator="ekf", sensor_noise="default", param_overrides={"SDLOG_MODE": mode, "SDLOG_PROFILE": profile}
        )
        self.log = FlightLogger(root, v.stack, v.params, 1, af.name, EPOCH_US)
        self.truth: dict[int, tuple] = {}
        self.steps = 0

    def each(self, sv) -> None:  # before each step: after the previous one's answer, as the node's _after_step
        t = sv.time
        for _, ev in sv.events[self._said :]:  # the node drains the events first, then steps the logger
            if hasattr(ev, "text"):
                self.log.text(ev.severity, ev.text)
        self._said = len(sv.events)
        self.log.step(t)
        p = sv.plant
        self.truth[round(t * 1e6)] = ((p.px, p.py, p.pz), (p.qw, p.qx, p.qy, p.qz))
        self.steps += 1
        if self.steps % 250 == 0:
            self.log.flush()

    _said = 0

    def fly(self):
        v, c = self.v, self.v.commander
        v.run(0.5, self.each)
        assert c.arm().ok and c.nav_commands.takeoff().ok
        v.run(9.0, self.each)
        assert c.mode is Mode.HOLD
        v.params.set("MPC_XY_CRUISE", 4.0)
        self.log.param_changed("MPC_XY_CRUISE", 4.0)
        self.changed_at = round(c.time * 1e6)
        v.run(1.0, self.each)
        assert c.nav_commands.land().ok
        v.run(12.0, self.each)
        assert not c.armed
        v.run(0.5, self.each)
        return self


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    return _Flight(tmp_path_factory.mktemp("ulog")).fly()


def _data(u: ULog) -> dict:
    return {d.name: d.data for d in u.data_list}


def test_one_file_per_flight_named_as_px4_and_read_by_pyulog(flight):
    paths = flight.log.paths
    assert len(paths) == 1 and not flight.log.active
    rel = paths[0].relative_to(flight.log.root).as_posix()
    start = min(flight.truth)  # the arming sample's neighbourhood: the name is the UTC time of the start
    assert rel[:11] == log_name(EPOCH_US + start)[:11] and rel.endswith(".ulg")
    u = ULog(str(paths[0]))
    info = u.msg_info_dict
    for key in ("sys_name", "ver_sw", "ver_hw", "sys_uuid", "time_ref_utc", "sys_airframe"):
        assert key in info
    assert info["sys_name"] == "PX4" and info["sys_airframe"] == flight.v.af.name


def test_topics_fields_and_types_are_px4s(flight):
    u = ULog(str(flight.log.paths[0]))
    names = {d.name for d in u.data_list}
    expected = set(selected(1)) - {"vehicle_command", "manual_control_setpoint"}  # no command, no sticks here
    assert expected <= names
    for d in u.data_list:
        fields = {f.field_name: f.type_str for f in d.field_data}
        for t, name in TOPICS[d.name].fields:
            if isinstance(t, ulog.Topic):
                continue
            base, _, n = t.partition("[")
            key = f"{name}[0]" if n else name
            assert fields[key] == base, (d.name, key)
    att = _data(u)["vehicle_attitude"]
    assert {"timestamp", "q[0]", "q[1]", "q[2]", "q[3]"} <= set(att)
    assert {"x", "y", "z", "vx", "vy", "vz", "ref_lat", "ref_lon"} <= set(_data(u)["vehicle_local_position"])
    assert {
        "e_x[0]",
        "e_v[2]",
        "e_r[1]",
        "e_omega[0]",
        "chi[2]",
        "f",
        "tau[2]",
        "rotor_speeds[2]",
        "servo_angle",
        "iterations",
    } <= set(_data(u)["tri_controller_status"])


@pytest.mark.parametrize(
    "name",
    [
        "vehicle_local_position",
        "vehicle_global_position",
        "vehicle_attitude",
        "vehicle_rates_setpoint",
        "vehicle_angular_velocity",
        "actuator_motors",
        "battery_status",
        "estimator_status",
        "estimator_innovations",
        "tri_controller_status",
        "sensor_combined",
        "vehicle_gps_position",
        "vehicle_magnetometer",
        "vehicle_air_data",
        "vehicle_attitude_setpoint",
    ],
)
def test_rates_are_the_default_profiles(flight, name):
    u = ULog(str(flight.log.paths[0]))
    ts = _data(u)[name]["timestamp"]
    rate = (len(ts) - 1) / ((ts[-1] - ts[0]) * 1e-6)
    ms = PROFILES[0][name]
    want = 1000.0 / ms if ms else 250.0  # 0: every sample (the plant's 4 ms step)
    if name == "vehicle_gps_position":
        want = 10.0  # every fix, at most every 100 ms: the plant's 10 Hz GPS
    assert rate == pytest.approx(want, rel=0.10), (name, rate)


def test_actuator_outputs_are_the_pwm_of_the_eight_outputs(flight):
    """PWM_MAIN 1..8 as pwm_out_sim reports them: a rotor's PWM is MIN + thrust * (MAX - MIN) of the
    actuator_motors sample at the same time, the spare outputs (function Disabled) at their disarmed value."""
    d = _data(ULog(str(flight.log.paths[0])))
    out, motors = d["actuator_outputs"], d["actuator_motors"]
    p = flight.v.params
    assert set(out["noutputs"]) == {8}
    at = {int(t): i for i, t in enumerate(motors["timestamp"])}
    armed = 0
    for i, t in enumerate(out["timestamp"]):
        j = at[int(t)]
        for n in range(3):
            c = motors[f"control[{n}]"][j]
            if math.isnan(c):
                want = p.get_int(f"PWM_MAIN_DIS{n + 1}")
            else:
                armed += 1
                lo, hi = p.get_int(f"PWM_MAIN_MIN{n + 1}"), p.get_int(f"PWM_MAIN_MAX{n + 1}")
                want = lo + c * (hi - lo)
            assert out[f"output[{n}]"][i] == pytest.approx(want, abs=0.51)
        for n in range(4, 8):
            assert out[f"output[{n}]"][i] == p.get_int(f"PWM_MAIN_DIS{n + 1}")
        assert all(out[f"output[{n}]"][i] == 0 for n in range(8, 16))
    assert armed > 3 * 150  # the flight's 20 s armed at 10 Hz


def test_parameters_with_defaults_and_the_change_in_flight(flight):
    u = ULog(str(flight.log.paths[0]))
    p = flight.v.params
    assert set(u.initial_parameters) == set(p.names())
    assert u.initial_parameters["MPC_XY_CRUISE"] == pytest.approx(3.0)
    assert u.initial_parameters["SDLOG_MODE"] == 0 and u.initial_parameters["SDLOG_PROFILE"] == 1
    defaults = u.get_default_parameters(0)
    assert all(defaults[d.name] == pytest.approx(d.default) for d in p.defs)
    ((t, name, value),) = u.changed_parameters
    assert name == "MPC_XY_CRUISE" and value == pytest.approx(4.0) and t == flight.changed_at


def test_every_statustext_is_a_logged_message_with_its_time(flight):
    u = ULog(str(flight.log.paths[0]))
    said = [(round(t * 1e6), s, text) for t, s, text in flight.v.statustexts()]
    logged = [(m.timestamp, m.log_level, m.message) for m in u.logged_messages]
    start = u.start_timestamp
    assert said and [(t, s + 48, m) for t, s, m in said if t >= start] == logged  # the disarm's included


def test_position_and_attitude_agree_with_the_truth(flight):
    d = _data(ULog(str(flight.log.paths[0])))
    lp = d["vehicle_local_position"]
    worst_h = worst_v = 0.0
    for i, t in enumerate(lp["timestamp"]):
        (x, y, z), _ = flight.truth[int(t)]
        eph, epv = lp["eph"][i], lp["epv"][i]
        worst_h = max(worst_h, math.hypot(lp["x"][i] - x, lp["y"][i] - y) / (3 * eph + 0.05))
        worst_v = max(worst_v, abs(lp["z"][i] - z) / (3 * epv + 0.05))
    assert worst_h < 1.0 and worst_v < 1.0  # within 3 sigma of the EKF's own accuracy
    att = d["vehicle_attitude"]
    worst = 0.0
    for i, t in enumerate(att["timestamp"]):
        _, q = flight.truth[int(t)]
        dot = abs(sum(att[f"q[{k}]"][i] * q[k] for k in range(4)))
        worst = max(worst, 2 * math.degrees(math.acos(min(1.0, dot))))
    assert worst < 3.0  # degrees: the EKF's attitude error with the data-sheet sensors


def test_the_accuracy_is_the_estimators_std(flight):
    """eph / epv, read from the EKF's covariance, are what its std() gives (the position sigmas), as float32."""
    v = flight.v
    topic = TOPICS["vehicle_local_position"]
    data = Samplers(v.stack, 1).bind("vehicle_local_position", 7)(round(v.commander.time * 1e6))
    assert data[:5] == struct.pack("<HBH", topic.size + 2, ord("D"), 7)
    values = dict(zip([name for _, name in topic.fields], struct.unpack("<" + topic.codes, data[5:])))
    std = v.stack.estimator.std()
    f32 = struct.Struct("<f")
    assert values["eph"] == f32.unpack(f32.pack(max(std[0], std[1])))[0] > 0.0
    assert values["epv"] == f32.unpack(f32.pack(std[2]))[0] > 0.0


def test_pyulog_cli_tools_run_on_it(flight, tmp_path):
    path = str(flight.log.paths[0])
    bindir = Path(sys.executable).parent
    info = subprocess.run([str(bindir / "ulog_info"), path], capture_output=True, text=True, timeout=60)
    assert info.returncode == 0 and "sys_name: PX4" in info.stdout and "vehicle_local_position" in info.stdout
    params = subprocess.run([str(bindir / "ulog_params"), path], capture_output=True, text=True, timeout=60)
    assert params.returncode == 0 and "SDLOG_PROFILE" in params.stdout
    csv = subprocess.run(
        [str(bindir / "ulog2csv"), "-o", str(tmp_path), path], capture_output=True, text=True, timeout=60
    )
    assert csv.returncode == 0 and any(p.name.endswith("vehicle_attitude_0.csv") for p in tmp_path.iterdir())


def test_trisitl_plot_draws_the_paper_figures_from_the_ulg(flight, tmp_path):
    """``trisitl plot`` on the .ulg: every figure, the flight's modes, its height and its texts. The CLI's
    entry point is called in this process (the same parsing and drawing as ``python -m trisitl.cli plot``,
    without a second interpreter importing matplotlib and drawing every figure again); its summary.json is
    what is checked."""
    import json

    from trisitl.cli import main

    path = flight.log.paths[0]
    out = tmp_path / "cli"
    assert main(["plot", str(path), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    from test_gcs_tools import FIGURES  # here, not at the top: KILLED imports this module as tests.*

    assert set(summary["figures"]) == set(FIGURES)  # the same figures as from a .tlog
    for name in FIGURES:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert summary["skipped"] == {} and summary["vehicle_system_id"] == 1
    armed = [m["mode"] for m in summary["modes"] if m["armed"]]
    assert armed[:1] == ["TAKEOFF"] and "HOLD" in armed and armed[-1] == "LAND"
    assert summary["max_altitude_m"] == pytest.approx(flight.v.params["MIS_TAKEOFF_ALT"], abs=0.3)
    d = _data(ULog(str(path)))
    c = d["tri_controller_status"]  # the controller's own e_x = x - x_d at its steps: the same error, 50 Hz
    e_x = [math.sqrt(sum(c[f"e_x[{i}]"][k] ** 2 for i in range(3))) for k in range(len(c["timestamp"]))]
    rms = math.sqrt(sum(e * e for e in e_x) / len(e_x))
    assert summary["rms_position_error_in_air_m"] == pytest.approx(rms, rel=0.05)
    assert summary["max_attitude_error_norm"] == pytest.approx(
        max(math.sqrt(sum(c[f"e_r[{i}]"][k] ** 2 for i in range(3))) for k in range(len(e_x))), abs=1e-5
    )
    assert summary["resolver_iterations_max"] == max(d["tri_controller_status"]["iterations"])
    assert [t["text"] for t in summary["statustexts"]] == [m.message for m in ULog(str(path)).logged_messages]
    assert "vehicle_local_position" in summary["position_source"]


# ================================================================ modes, crashes, the disk
def test_sdlog_mode_disabled_and_from_boot(tmp_path):
    off = _Flight(tmp_path / "off", mode=-1)
    off.v.run(0.5, off.each)
    assert off.v.commander.arm().ok
    off.v.run(0.5, off.each)
    assert off.log.paths == []
    boot = _Flight(tmp_path / "boot", mode=2)
    boot.v.run(0.5, boot.each)
    assert boot.log.active and len(boot.log.paths) == 1  # before arming
    assert boot.v.commander.arm().ok
    boot.v.run(0.5, boot.each)
    assert boot.v.commander.disarm().ok
    boot.v.run(0.5, boot.each)
    assert boot.log.active and len(boot.log.paths) == 1  # until shutdown: one file, still open
    boot.log.close()
    u = ULog(str(boot.log.paths[0]))
    assert list(_data(u)["vehicle_status"]["arming_state"]).count(2) >= 1


def test_sdlog_mode_4_from_the_first_arming_until_shutdown_and_3_never(tmp_path):
    f = _Flight(tmp_path / "four", mode=4)
    f.v.run(0.5, f.each)
    assert f.log.paths == []  # not before the arming
    for _ in range(2):  # two flights, one file
        assert f.v.commander.arm().ok
        f.v.run(0.5, f.each)
        assert f.v.commander.disarm().ok
        f.v.run(0.5, f.each)
    assert f.log.active and len(f.log.paths) == 1
    f.log.close()
    states = list(_data(ULog(str(f.log.paths[0])))["vehicle_status"]["arming_state"])
    assert [a for i, a in enumerate(states) if i == 0 or a != states[i - 1]] == [2, 1, 2, 1]
    three = _Flight(tmp_path / "three", mode=3)
    three.v.run(0.5, three.each)
    assert three.v.commander.arm().ok
    three.v.run(0.5, three.each)
    assert three.log.paths == []


def test_a_buffer_the_disk_cannot_take_is_a_dropout(tmp_path):
    f = _Flight(tmp_path, mode=2)
    f.log.max_buffer = 2000
    f.steps = 1  # no flush from each(): the buffer fills
    f.v.run(1.0, lambda sv: f.log.step(sv.time))
    f.log.flush()
    f.log.close()
    u = ULog(str(f.log.paths[0]))
    ts = _data(u)["sensor_combined"]["timestamp"]
    lost = 1.0 + 0.996 - ts[-1] * 1e-6  # s: from the last sample kept to the end of the run
    assert len(u.dropouts) == 1 and u.dropouts[0].duration == pytest.approx(lost * 1000, abs=10)  # 2 samples


def test_a_full_disk_stops_the_log_and_the_vehicle_flies_on(tmp_path):
    f = _Flight(tmp_path)
    f.log.min_free_bytes, f.log._free = 50, lambda path: 10
    f.v.run(0.3, f.each)
    assert f.v.commander.arm().ok and f.v.commander.nav_commands.takeoff().ok
    f.v.run(3.0, f.each)
    assert f.log.paths == [] and "storage almost full" in f.log.stopped
    assert -f.v.plant.pz > 1.0  # climbing all the same


KILLED = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, sys.argv[2])
    from tests.test_flight_logger import _Flight
    f = _Flight(__import__("pathlib").Path(sys.argv[1]), mode=2)
    f.v.run(2.1, f.each)  # 525 samples: flushed after the 250th and the 500th
    print("flushed", flush=True)
    f.v.run(0.5, lambda sv: f.log.step(sv.time))  # buffered, never flushed
    print("buffered", flush=True)
    time.sleep(60)
""")


def test_kill_9_leaves_a_file_pyulog_reads_to_the_last_flush(tmp_path):
    repo = Path(__file__).resolve().parents[1]
    proc = subprocess.Popen(
        [sys.executable, "-c", KILLED, str(tmp_path), str(repo)],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(repo)},
    )
    try:
        assert proc.stdout.readline().strip() == "flushed"
        assert proc.stdout.readline().strip() == "buffered"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    (path,) = tmp_path.rglob("*.ulg")
    u = ULog(str(path))
    ts = _data(u)["sensor_combined"]["timestamp"]
    assert len(ts) == 499  # every sample up to the last flush (the first sample is logged by the second step)
    assert ts[0] == 1_000_000 and ts[-1] == 1_000_000 + 498 * 4000  # none of the 0.6 s buffered after it


def test_sticks_are_logged_as_manual_control_setpoint_and_go_invalid_when_they_stop(tmp_path):
    """MANUAL_CONTROL as PX4 scales it (x pitch, y roll, r yaw -1000..1000, z throttle 0..1000) in the
    log as PX4's manual_control_setpoint (-1..1); half a second after the last one it is not valid."""
    f = _Flight(tmp_path)
    v, c = f.v, f.v.commander
    v.run(0.5, f.each)
    assert c.arm().ok and c.nav_commands.takeoff().ok
    v.run(9.0, f.each)

    def sticks(sv) -> None:
        assert c.nav_commands.manual_control(250.0, -500.0, 750.0, 100.0).ok
        f.each(sv)

    v.run(1.0, sticks)
    v.run(1.0, f.each)
    assert c.nav_commands.land().ok
    v.run(12.0, f.each)
    assert not c.armed
    v.run(0.5, f.each)
    m = _data(ULog(str(f.log.paths[0])))["manual_control_setpoint"]
    valid = [i for i, ok in enumerate(m["valid"]) if ok]
    assert len(valid) >= 4  # 1 s of sticks at the default profile's 5 Hz
    for i in valid:
        assert (m["pitch"][i], m["roll"][i], m["yaw"][i]) == pytest.approx((0.25, -0.5, 0.1))
        assert m["throttle"][i] == pytest.approx(0.5)  # z 750 of 0..1000 is +0.5 of -1..1
    assert not m["valid"][-1]  # the sticks stopped: the last sample says so
