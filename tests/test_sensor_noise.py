"""Sensor error models of the plant (sitl_plant.sensors.NoiseConfig, SensorModel.read).

Expected numbers are computed here from the data-sheet values and the
sensor rate (white sigma = density * sqrt(rate), random-walk variance =
walk^2 * t), not read back from the code's derived constants.
"""

import argparse
import dataclasses
import math
import random
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

import pytest

from trisitl import launcher
from trisitl_foundation import hil
from trisitl_foundation.geodesy import geodetic_to_ned
from trisitl_foundation.hil import DEFAULT_HOME
from trisitl_foundation.mavlink_io import UdpLink, mavlink

from sitl_plant import bridge
from sitl_plant.bridge import PlantCore
from sitl_plant.dynamics import PlantOutputs, RigidBodyState
from sitl_plant.sensors import (
    DEFAULT,
    OFF,
    NoiseConfig,
    NoiseConfigError,
    SensorModel,
    isa_altitude,
    isa_pressure,
    load_noise_config,
    noise_config,
)

pytestmark = pytest.mark.timeout(60)

RATE = 250.0
DEG = math.pi / 180.0
G0 = 9.80665
EXAMPLE = Path(__file__).resolve().parent.parent / "sitl_plant" / "noise_default.toml"


def _rest(position=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0)):
    st = RigidBodyState(position, velocity, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    R = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    return PlantOutputs(0.0, st, R, (0.0, 0.0, 0.0), (0.0, 0.0, -G0), True, (0.0, 0.0, 0.0), 0.0)


def _controls(k):
    """A flight that climbs, tilts and spins (open loop): every sensor sees motion."""
    return [min(1.0, k / 40.0), 0.5 + k / 500.0, 0.6, math.sin(k / 9.0)] + [0.0] * 12


def _fly(core, steps):
    rows = []
    for k in range(steps):
        rows.append([m.to_dict() for m in core.messages()])
        core.apply_controls(_controls(k))
        core.advance()
    return rows


def _diff_sigma(xs):
    """Sigma of the white part of a series: sd of first differences / sqrt(2) (blind to bias and slow drift)."""
    return statistics.pstdev([b - a for a, b in zip(xs, xs[1:])]) / math.sqrt(2.0)


# ------------------------------------------------------------------ off
def test_off_is_the_ideal_sensors_bit_for_bit(airframe):
    assert noise_config("off") is OFF and noise_config(None) is OFF and OFF.is_off and NoiseConfig().is_off
    ideal = SensorModel()
    cores = [PlantCore(airframe), PlantCore(airframe, seed=9, noise="off"), PlantCore(airframe, noise=NoiseConfig())]
    assert not any(c.sensors.noisy for c in cores)
    for k in range(300):
        out, geo, acc, gyro, mag, baro, gps = cores[1].readings()
        # exactly the ideal models (the code the plant had before noise existed)
        assert geo == ideal.geodetic(out) and (acc, gyro) == ideal.imu(out)
        assert mag == ideal.mag(out) and baro == ideal.baro(out, geo)
        assert gps == (ideal.gps(out, geo) if k % 25 == 0 else None)
        msgs = [[m.to_dict() for m in c.messages()] for c in cores]
        assert msgs[0] == msgs[1] == msgs[2]
        for c in cores:
            c.apply_controls(_controls(k))
            c.advance()
    assert math.dist(cores[0].plant.state.position, (0.0, 0.0, 0.0)) > 0.5  # it flew


# ------------------------------------------------------- white noise sigma
def test_default_white_noise_sigma_at_rest_matches_the_data_sheets():
    # the data sheet numbers, converted here
    gyro_density = 0.014 * DEG  # BMI088: 0.014 deg/s/sqrt(Hz)
    accel_density = 175e-6 * G0  # BMI088: 175 ug/sqrt(Hz)
    mag_rms = 15e-9 / 1e-4  # RM3100 at cycle count 200: 15 nT, in gauss
    baro_rms = 0.027  # MS5611 at OSR 1024: 0.027 mbar = hPa
    assert DEFAULT.gyro_noise_density == pytest.approx(gyro_density, rel=1e-12)
    assert DEFAULT.accel_noise_density == pytest.approx(accel_density, rel=1e-12)
    assert DEFAULT.mag_noise == pytest.approx(mag_rms) and DEFAULT.baro_noise == pytest.approx(baro_rms * 100.0)
    expected = {
        "gyro": gyro_density * math.sqrt(RATE),
        "accel": accel_density * math.sqrt(RATE),
        "mag": mag_rms,
        "baro": baro_rms,
    }
    assert expected["gyro"] == pytest.approx(3.863e-3, rel=1e-3)  # rad/s per sample at 250 Hz
    assert expected["accel"] == pytest.approx(2.714e-2, rel=1e-3)  # m/s^2 per sample

    sm = SensorModel(noise="default", seed=1, rate=RATE)
    out = _rest()
    n = 20000
    series = {k: [[], [], []] for k in ("gyro", "accel", "mag")}
    pressure = []
    for k in range(n):
        r = sm.read(out, k)
        for name in series:
            for axis, v in enumerate(getattr(r, name)):
                series[name][axis].append(v)
        pressure.append(r.baro[0])
    for name, axes in series.items():
        for xs in axes:
            assert _diff_sigma(xs) == pytest.approx(expected[name], rel=0.03), name
    assert _diff_sigma(pressure) == pytest.approx(expected["baro"], rel=0.03)
    hpa, _, alt = sm.read(out, n).baro  # the pressure altitude is the noisy pressure's
    assert alt == pytest.approx(isa_altitude(hpa * 100.0), abs=1e-9) and alt != DEFAULT_HOME[2]


def test_turn_on_biases_are_drawn_once_per_run_with_the_data_sheet_sigma():
    out = _rest()
    gyro, accel = [], []
    for seed in range(400):
        r = SensorModel(noise="default", seed=seed).read(out, 0)
        gyro.extend(r.gyro)
        accel.extend(a - s for a, s in zip(r.accel, out.specific_force))
    # one sample = turn-on bias + white noise; the white part is known (test above)
    white_g, white_a = 0.014 * DEG * math.sqrt(RATE), 175e-6 * G0 * math.sqrt(RATE)
    assert math.sqrt(statistics.pvariance(gyro) - white_g**2) == pytest.approx(1.0 * DEG, rel=0.1)  # +-1 deg/s
    assert math.sqrt(statistics.pvariance(accel) - white_a**2) == pytest.approx(20e-3 * G0, rel=0.1)  # +-20 mg


# ------------------------------------------------------ bias random walk
def test_bias_random_walk_variance_grows_linearly_with_time():
    walks = {
        "gyro": DEFAULT.gyro_bias_random_walk,
        "accel": DEFAULT.accel_bias_random_walk,
        "baro": DEFAULT.baro_bias_random_walk,
    }
    # the walks alone: white noise and turn-on biases off, so a reading minus the truth is the bias
    cfg = dataclasses.replace(
        OFF,
        gyro_bias_random_walk=walks["gyro"],
        accel_bias_random_walk=walks["accel"],
        baro_bias_random_walk=walks["baro"],
    )
    out = _rest()
    p0 = isa_pressure(DEFAULT_HOME[2])
    horizons = (25, 100)  # steps after the first sample: 0.1 s and 0.4 s; many short runs beat few long ones
    seen = {(name, h): [] for name in walks for h in horizons}
    for seed in range(1200):
        sm = SensorModel(noise=cfg, seed=seed, rate=RATE)
        for k in range(horizons[-1] + 1):
            r = sm.read(out, k)
            if k in horizons:
                assert r.gyro == sm.gyro_bias and r.baro[0] * 100.0 - p0 == pytest.approx(sm.baro_bias, abs=1e-6)
                seen["gyro", k].extend(r.gyro)
                seen["accel", k].extend(a - s for a, s in zip(r.accel, out.specific_force))
                seen["baro", k].append(r.baro[0] * 100.0 - p0)
    for name, walk in walks.items():
        var = {h: statistics.fmean(x * x for x in seen[name, h]) for h in horizons}
        for h in horizons:
            assert var[h] == pytest.approx(walk**2 * h / RATE, rel=0.2), (name, h)  # walk^2 * t
        assert var[100] / var[25] == pytest.approx(4.0, rel=0.3 if name == "baro" else 0.2), name


# ------------------------------------------------------------------ GPS
def test_gps_latency_delays_the_position_by_the_configured_time(airframe):
    latency = 0.12
    cfg = dataclasses.replace(OFF, gps_latency=latency)  # latency alone: the position is exact, only late
    core = PlantCore(airframe, rate=RATE, noise=cfg)
    assert core.sensors.gps_latency_steps == 30
    v, dt = 5.0, 1.0 / RATE

    def at_constant_velocity(c):  # put the vehicle where constant velocity north takes it, every step
        t = c.step_index * dt
        c.plant.reset(RigidBodyState((v * t, 0.0, -50.0), (v, 0.0, 0.0)), time=t)

    at_constant_velocity(core)
    fixes = []
    for k in range(200):
        msgs = {m.get_type(): m for m in core.messages()}
        t = k * dt
        truth = msgs["HIL_STATE_QUATERNION"]
        assert geodetic_to_ned(DEFAULT_HOME, truth.lat * 1e-7, truth.lon * 1e-7, truth.alt * 1e-3)[0] == pytest.approx(
            v * t, abs=0.02
        )  # ground truth: now, not late
        if "HIL_GPS" in msgs:
            g = msgs["HIL_GPS"]
            n, e, d = geodetic_to_ned(DEFAULT_HOME, g.lat * 1e-7, g.lon * 1e-7, g.alt * 1e-3)
            fixes.append((t, n, g.vn))
            assert (e, d) == pytest.approx((0.0, -50.0), abs=0.02)
        core.advance()
        at_constant_velocity(core)
    assert [round(t / 0.1) for t, _, _ in fixes] == list(range(8))  # still 10 Hz
    for t, n, vn in fixes:
        assert n == pytest.approx(v * max(t - latency, 0.0), abs=0.02), t  # the fix of t - latency
        assert vn == 500
    # at 240 Hz the latency rounds to whole steps: 29 x 4167 us
    assert PlantCore(airframe, rate=240.0, noise=cfg).sensors.gps_latency_steps == 29


def test_gps_accuracy_fields_come_from_the_configured_sigmas(airframe):
    g = PlantCore(airframe, noise="default").messages()[0]
    assert g.get_type() == "HIL_GPS"
    # u-blox ZED-F9P RTK fixed, 0.01 m CEP: 0.01 / 1.1774 = 0.0085 m per axis = Gauss-Markov 0.008 (+) white 0.003;
    # vertical 0.01 m R50: 0.01 / 0.6745 = 0.0148 m = 0.014 (+) 0.005
    assert 0.01 / math.sqrt(2.0 * math.log(2.0)) == pytest.approx(math.hypot(0.008, 0.003), rel=1e-2)
    assert 0.01 / 0.6745 == pytest.approx(math.hypot(0.014, 0.005), rel=1e-2)
    assert (g.eph, g.epv) == (1, 1)  # cm, as PX4 reads HIL_GPS
    assert (g.fix_type, g.satellites_visible) == (6, 10)  # RTK fixed
    # u-blox NEO-M9N 1.5 m CEP: 1.5 / 1.1774 = 1.274 m per axis = Gauss-Markov 1.25 m (+) white 0.25 m
    g = PlantCore(airframe, noise="m9n").messages()[0]
    assert 1.5 / math.sqrt(2.0 * math.log(2.0)) == pytest.approx(math.hypot(1.25, 0.25), rel=1e-3)
    assert (g.eph, g.epv) == (round(100 * math.hypot(1.25, 0.25)), round(100 * math.hypot(2.0, 0.4)))  # 127, 204
    assert g.fix_type == 3
    off = PlantCore(airframe).messages()[0]
    assert (off.eph, off.epv, off.fix_type) == (30, 40, 3)


def test_gps_position_error_is_a_gauss_markov_process():
    # a fix every step (gps rate = rate) and tau = 100 fixes, so the correlation shows in a few hundred steps
    sigma, tau = 1.25, 0.4
    cfg = dataclasses.replace(OFF, gps_pos_markov_h=sigma, gps_markov_tau=tau)
    out = _rest()
    err = {0: [], 100: [], 200: []}
    for seed in range(200):
        sm = SensorModel(noise=cfg, seed=seed, rate=RATE, gps_rate=RATE)
        for k in range(201):
            fix = sm.read(out, k).gps
            if k in err:
                n, e, _ = geodetic_to_ned(DEFAULT_HOME, fix.lat * 1e-7, fix.lon * 1e-7, fix.alt * 1e-3)
                err[k].extend((n, e))
            if k == 200:  # the true error of the fix just sent, to score an estimator against
                assert (n, e) == pytest.approx(sm.gps_error_ned[:2], abs=0.02)
    for k in err:  # stationary from the first fix: the same spread at every horizon
        assert statistics.pstdev(err[k]) == pytest.approx(sigma, rel=0.2), k
    rho = statistics.correlation(err[0], err[100])
    assert rho == pytest.approx(math.exp(-100 / RATE / tau), abs=0.15)  # exp(-1) = 0.37 after one tau
    assert statistics.correlation(err[0], err[200]) < rho


# ---------------------------------------------------------- reproducible
def test_same_seed_same_samples_other_seed_other_samples_truth_untouched(airframe):
    a, again = (_fly(PlantCore(airframe, seed=11, noise="default"), 150) for _ in range(2))
    b = _fly(PlantCore(airframe, seed=12, noise="default"), 150)
    off = _fly(PlantCore(airframe), 150)
    assert a == again  # same seed: every message of every step, identical
    sensors = lambda rows, kind: [m for step in rows for m in step if m["mavpackettype"] == kind]  # noqa: E731
    for kind in ("HIL_SENSOR", "HIL_GPS"):
        pairs = list(zip(sensors(a, kind), sensors(b, kind)))
        assert pairs and all(x != y for x, y in pairs), kind  # another seed: every sample differs
    # the ground truth is the same, with or without noise (open loop: the physics never sees the sensors)
    assert (
        sensors(a, "HIL_STATE_QUATERNION") == sensors(b, "HIL_STATE_QUATERNION") == sensors(off, "HIL_STATE_QUATERNION")
    )


def test_a_step_reads_once_and_every_step_reads_sent_or_not(airframe):
    quiet, talking = PlantCore(airframe, seed=3, noise="default"), PlantCore(airframe, seed=3, noise="default")
    for _ in range(40):
        quiet.advance()  # free-run before any autopilot: nothing is sent
        talking.messages()
        talking.advance()
    first = [m.to_dict() for m in talking.messages()]
    assert [m.to_dict() for m in talking.messages()] == first  # a re-sent step carries the same numbers
    assert [m.to_dict() for m in quiet.messages()] == first  # the samples do not depend on when sending began
    sm = SensorModel(noise="default")
    sm.read(_rest(), 0)
    with pytest.raises(ValueError, match="in order"):
        sm.read(_rest(), 2)


def test_plant_core_and_a_headless_sensor_model_give_the_same_readings(airframe):
    core = PlantCore(airframe, seed=5, noise="default")
    harness = SensorModel(DEFAULT_HOME, seed=5, noise="default", rate=RATE)  # what an in-process harness builds
    for k in range(120):
        out, *readings = core.readings()
        assert tuple(readings) == tuple(harness.read(core.plant.outputs(), k))
        core.apply_controls(_controls(k))
        core.advance()


# ------------------------------------------------------------- the file
def _write(tmp_path, text, name="noise.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "text, key",
    [
        ("[gyro]\nnoise_densty = 1e-4\n", "gyro.noise_densty"),  # misspelt
        ('[baro]\nnoise = "loud"\n', "baro.noise"),  # wrong type
        ("[gps]\nlatency = -0.1\n", "gps.latency"),  # negative
        ("[gps]\nlatency = 120\n", "gps.latency"),  # milliseconds written as seconds
        ("[gps]\nmarkov_tau = 0\n", "gps.markov_tau"),
        ("[accel]\nturn_on_bias = true\n", "accel.turn_on_bias"),
        ("[mag]\noffset = [0.1, 0.2]\n", "mag.offset"),
        ("[lidar]\nnoise = 1\n", "lidar"),  # unknown section
        ("gyro = 3\n", "gyro"),  # not a table
        ('base = "loud"\n', "base"),
    ],
)
def test_a_malformed_noise_file_is_refused_naming_the_key_and_the_file(tmp_path, text, key):
    p = _write(tmp_path, text)
    with pytest.raises(NoiseConfigError) as exc:
        load_noise_config(p)
    assert f"'{key}'" in str(exc.value) and str(p) in str(exc.value)


def test_noise_file_syntax_errors_missing_files_and_the_command_lines(tmp_path, capsys):
    bad = _write(tmp_path, "[gyro\nnoise_density = 1\n", "broken.toml")
    with pytest.raises(NoiseConfigError, match="not valid TOML") as exc:
        load_noise_config(bad)
    assert str(bad) in str(exc.value)
    with pytest.raises(NoiseConfigError, match="cannot read"):
        noise_config(str(tmp_path / "missing.toml"))
    typo = _write(tmp_path, "[gps]\nlatencyy = 0.1\n", "typo.toml")
    # trisitl plant: argparse refuses it, naming the key and the file
    with pytest.raises(SystemExit) as stop:
        bridge.main(["--sensor-noise", str(typo), "--duration", "0"])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and "gps.latencyy" in err and str(typo) in err
    # trisitl run: refused before any process starts; good options reach the plant's command line
    p = argparse.ArgumentParser()
    launcher.add_arguments(p)
    assert launcher.run(p.parse_args(["--sensor-noise", str(typo)])) == 2
    assert "gps.latencyy" in capsys.readouterr().err
    plant, auto = launcher.commands(p.parse_args([]))  # the presets' sensors: data-sheet errors / ideal
    assert "--sensor-noise=default" in plant and plant[plant.index("--seed") + 1] == "0"
    plant, auto = launcher.commands(p.parse_args(["--preset", "paper"]))
    assert "--sensor-noise=off" in plant
    plant, auto = launcher.commands(p.parse_args(["--preset", "paper", "--sensor-noise", "m9n"]))
    assert "--sensor-noise=m9n" in plant
    plant, auto = launcher.commands(p.parse_args(["--sensor-noise", "default", "--seed", "7"]))
    assert "--sensor-noise=default" in plant and plant[plant.index("--seed") + 1] == "7"
    assert "--sensor-noise=default" not in auto and "--seed" not in auto
    # and the plant parses what the launcher writes
    q = argparse.ArgumentParser()
    bridge.add_arguments(q)
    args = q.parse_args(plant[plant.index("plant") + 1 :])
    assert args.sensor_noise is DEFAULT and args.seed == 7
    assert q.parse_args([]).sensor_noise is OFF and q.parse_args([]).seed == 0


def test_missing_keys_take_the_default_preset_or_the_base(tmp_path):
    only = load_noise_config(_write(tmp_path, "[gps]\nlatency = 0.2\n"))
    assert only == dataclasses.replace(DEFAULT, gps_latency=0.2) and only.name == str(tmp_path / "noise.toml")
    gyro_only = load_noise_config(_write(tmp_path, 'base = "off"\n[gyro]\nnoise_density = 1e-4\n', "g.toml"))
    assert gyro_only == dataclasses.replace(OFF, gyro_noise_density=1e-4) and not gyro_only.is_off
    zeros = load_noise_config(_write(tmp_path, 'base = "off"\n[mag]\noffset = [0, 0, 0]\n', "z.toml"))
    assert zeros.is_off


def test_the_example_file_is_the_default_preset():
    ex = load_noise_config(EXAMPLE)
    for f in dataclasses.fields(NoiseConfig):
        if f.name != "name":
            assert getattr(ex, f.name) == pytest.approx(getattr(DEFAULT, f.name), rel=1e-3), f.name


# ------------------------------------------------------- the plant process
@pytest.mark.sitl
def test_the_plant_process_sends_the_seeded_samples_of_each_step(airframe):
    """Over UDP, free-running: HIL_SENSOR of step k is the in-process PlantCore's step k for that seed."""
    for _ in range(50):
        instance = 40 + random.randrange(150)
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            probe.bind(("127.0.0.1", hil.PLANT_PORT_BASE + instance))
            break
        except OSError:
            continue
        finally:
            probe.close()
    else:
        pytest.skip("no free plant port")
    port = hil.PLANT_PORT_BASE + instance
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys; from sitl_plant.bridge import main; sys.exit(main(sys.argv[1:]))",
            "--instance",
            str(instance),
            "--sensor-noise",
            "default",
            "--seed",
            "3",
            "--duration",
            "10",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    link = UdpLink(("127.0.0.1", 0), ("127.0.0.1", port), 1, 1, remember_peers=False)
    got = []
    try:
        hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_TRICOPTER, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0, 3)
        end = time.monotonic() + 10.0
        while len([m for m in got if m.get_type() == "HIL_SENSOR"]) < 30:  # never answered: it free-runs
            assert time.monotonic() < end and proc.poll() is None, "no HIL_SENSOR from the plant"
            link.send(hb, ("127.0.0.1", port))
            if link.wait(0.05):
                got.extend(m for m, _ in link.poll())
    finally:
        link.close()
        proc.terminate()
        out, _ = proc.communicate(timeout=10.0)
    assert "plant: sensor noise default, seed 3" in out
    steps = {(m.time_usec - bridge.EPOCH_USEC) // 4000: m for m in got if m.get_type() == "HIL_SENSOR"}
    gps = {(m.time_usec - bridge.EPOCH_USEC) // 4000: m for m in got if m.get_type() == "HIL_GPS"}
    core = PlantCore(airframe, seed=3, noise="default")  # at rest, controls zero: the same truth as the plant's
    for k in range(max(steps) + 1):
        if k in steps:
            _, _, acc, gyro, mag, baro, fix = core.readings()
            m = steps[k]
            wire = (
                m.xacc,
                m.yacc,
                m.zacc,
                m.xgyro,
                m.ygyro,
                m.zgyro,
                m.xmag,
                m.ymag,
                m.zmag,
                m.abs_pressure,
                m.pressure_alt,
            )
            assert wire == pytest.approx((*acc, *gyro, *mag, baro[0], baro[2]), rel=1e-6, abs=1e-9)  # float32
            if k in gps:
                g = gps[k]
                assert (g.lat, g.lon, g.alt, g.vn, g.ve, g.vd, g.eph) == tuple(fix[:6]) + (fix.eph,)
        core.advance()
    assert gps  # some fixes were compared too


def test_the_gps_fix_type_is_configurable_and_checked():
    from sitl_plant.sensors import noise_config_from_dict

    assert noise_config_from_dict({"base": "m9n", "gps": {"fix_type": 5}}).gps_fix_type == 5  # RTK float
    for bad in (2, 7, 6.5, True, "6"):
        with pytest.raises(NoiseConfigError, match="gps.fix_type"):
            noise_config_from_dict({"gps": {"fix_type": bad}}, "f.toml")
