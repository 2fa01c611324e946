"""Wind: Dryden turbulence against its spectra, gusts, the plant in wind, the wind options (docs/wind.md)."""

import argparse
import dataclasses
import math

import numpy as np
import pytest

from sitl_plant import bridge, options
from sitl_plant.actuators import ActuatorCommand
from sitl_plant.dynamics import Plant, PlantConfig, RigidBodyState
from sitl_plant.wind import FOOT, KNOT, Gust, TurbulenceConfig, WindField, check_wind_acts, low_altitude, psd_u, psd_vw
from trisitl import launcher
from trisitl_foundation.airframe import load_airframe

STOP = ActuatorCommand.stopped()

# the spectral sample: 2^17 steps of 50 ms (109 minutes) at 10 m, V = 40 m/s: T_u = 1.7 s, T_w = 0.25 s
DT, N, ALT, V, W20 = 0.05, 2**17, 10.0, 40.0, 12.0
MEAN = (3.0, 4.0, 0.0)  # along-wind: (0.6, 0.8) north-east


@pytest.fixture(scope="module")
def dryden():
    field = WindField(MEAN, TurbulenceConfig(W20, seed=11), (), DT)
    x = np.array([field.wind(k * DT, ALT, V) for k in range(N)]) - np.array(MEAN)
    cn, ce = 0.6, 0.8
    u = x[:, 0] * cn + x[:, 1] * ce  # along the mean wind
    v = -x[:, 0] * ce + x[:, 1] * cn  # across it, 90 deg clockwise from above
    return np.column_stack([u, v, x[:, 2]])


def _analytic(dryden_params):
    sigma_u, sigma_w, L_u, L_w, _ = dryden_params
    return ((psd_u, sigma_u, L_u), (psd_vw, sigma_u, L_u), (psd_vw, sigma_w, L_w))


def test_low_altitude_intensities_and_scale_lengths():
    su, sw, Lu, Lw, h = low_altitude(1000 * FOOT, 10.0)
    # at 1000 ft the low-altitude model meets the medium-altitude one: isotropic, L = 1000 ft
    assert (su, sw) == pytest.approx((1.0, 1.0))
    assert (Lu, Lw) == pytest.approx((1000 * FOOT, 1000 * FOOT))
    su, sw, Lu, Lw, h = low_altitude(50 * FOOT, 10.0)
    c = 0.177 + 0.000823 * 50
    assert sw == pytest.approx(1.0) and su == pytest.approx(1.0 / c**0.4)
    assert Lw == pytest.approx(50 * FOOT) and Lu == pytest.approx(50 * FOOT / c**1.2)
    assert low_altitude(0.0, 10.0) == low_altitude(10 * FOOT, 10.0) == low_altitude(-4.0, 10.0)  # clamped at 10 ft
    assert low_altitude(5000.0, 10.0) == low_altitude(1000 * FOOT, 10.0)
    assert TurbulenceConfig.parse("moderate").w20 == pytest.approx(30 * KNOT)
    assert TurbulenceConfig.parse("Light", seed=4) == TurbulenceConfig(15 * KNOT, 4)
    assert TurbulenceConfig.parse("severe").w20 == pytest.approx(23.15, abs=0.01)
    assert TurbulenceConfig.parse("6.5").w20 == 6.5


def test_variances_are_the_dryden_intensities(dryden):
    sigma_u, sigma_w, L_u, L_w, _ = low_altitude(ALT, W20)
    duration = N * DT
    # standard error of a sample variance: sqrt(2 int rho^2 / D); int rho^2 = T (u), 0.625 T (v, w)
    for i, (sigma, T, k) in enumerate(((sigma_u, L_u / V, 1.0), (sigma_u, L_u / V, 0.625), (sigma_w, L_w / V, 0.625))):
        se = math.sqrt(2.0 * k * T / duration)
        assert dryden[:, i].var() / sigma**2 == pytest.approx(1.0, abs=4.0 * se), "uvw"[i]
        assert abs(dryden[:, i].mean()) < 4.0 * sigma * math.sqrt(2.0 * T / duration)


def test_spectra_are_the_dryden_forms(dryden):
    from scipy import signal

    nperseg = 2048
    f, P = signal.welch(dryden, fs=1.0 / DT, nperseg=nperseg, axis=0)  # one-sided, per Hz
    segments = 2 * N // nperseg - 1
    fs = 1.0 / DT
    folds = np.arange(-300, 301)  # the continuous PSD folded at the sample rate: a sampled series' spectrum
    for i, (psd, sigma, L) in enumerate(_analytic(low_altitude(ALT, W20))):
        for fc in (0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 8.0):
            band = (f >= fc / 1.2) & (f <= fc * 1.2)
            measured = P[band, i].mean() / (2.0 * math.pi)  # per rad/s
            omega = 2.0 * math.pi * np.abs(f[band, None] + folds[None, :] * fs)
            analytic = psd(omega, sigma, L, V).sum(axis=1).mean()
            # standard error of Welch's Hann/50 % estimate averaged over the band (1.5 bins per independent value)
            se = 1.0 / math.sqrt(0.9 * segments * max(1.0, band.sum() / 1.5))
            assert measured / analytic == pytest.approx(1.0, abs=4.0 * se), f"{'uvw'[i]} at {fc} Hz"


def test_same_seed_same_series_and_different_seeds_differ():
    def series(seed, n=500):
        field = WindField((2.0, 0.0, 0.0), TurbulenceConfig(8.0, seed), (), 0.004)
        return [field.wind(k * 0.004, 5.0 + 0.01 * k, 3.0) for k in range(n)]

    assert series(3) == series(3)
    assert series(3) != series(4)
    assert series(3)[0] != (2.0, 0.0, 0.0)  # stationary from the first sample: no start-up transient


def test_turbulence_keeps_its_variance_when_speed_and_altitude_change():
    field = WindField((0.0, 0.0, 0.0), TurbulenceConfig(10.0, 5), (), 0.02)
    n = 40000
    x = np.array([field.wind(k * 0.02, ALT, 60.0 if k % 2 else 20.0) for k in range(n)])
    sigma_u, sigma_w, *_ = low_altitude(ALT, 10.0)
    # the filter changes its time constant every step; the exact discretisation keeps the stationary covariance
    assert x[:, 2].var() / sigma_w**2 == pytest.approx(1.0, abs=0.06)
    assert x[:, 0].var() / sigma_u**2 == pytest.approx(1.0, abs=0.2)


def test_one_minus_cosine_gust_shape_and_timing():
    g = Gust.parse("2,4,1,-2,0.5")
    assert g == Gust(2.0, 4.0, (1.0, -2.0, 0.5))
    assert g.at(1.99) == (0.0, 0.0, 0.0) and g.at(6.01) == (0.0, 0.0, 0.0)
    assert g.at(2.0) == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)
    assert g.at(4.0) == pytest.approx((1.0, -2.0, 0.5))  # the peak at mid-duration
    assert g.at(3.0) == pytest.approx((0.5, -1.0, 0.25))  # 1/2 (1 - cos(pi/2))
    assert g.at(6.0) == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)
    field = WindField((1.0, 0.0, 0.0), None, (g, Gust(3.0, 2.0, (0.0, 0.0, 1.0))), 0.1)
    w = [field.wind(k * 0.1, 10.0, 0.0) for k in range(80)]
    assert w[10] == (1.0, 0.0, 0.0)  # t = 1 s: only the mean
    assert w[40] == pytest.approx((2.0, -2.0, 1.5))  # both peak at t = 4 s
    for bad in ("1,2,3", "1,0,0,0,0", "-1,1,0,0,0", "1,2,x,0,0", "1,2,nan,0,0"):
        with pytest.raises(ValueError, match="gust"):
            Gust.parse(bad)


def _draggy(c=0.05):
    return dataclasses.replace(load_airframe(), drag_coefficient=c)


def _weightless(af, **wind):
    """A plant whose weight is carried by a constant force: only the drag moves it."""
    return Plant(
        af, PlantConfig(ground=False, ideal_actuators=True, disturbance_force=(0.0, 0.0, -af.mass * af.g), **wind)
    )


def test_the_plant_drifts_with_the_mean_wind_through_drag():
    af, W = _draggy(0.05), 6.0
    p = _weightless(af, wind=(0.0, W, 0.0))
    steps = 2500
    for _ in range(steps):
        p.step(STOP)
    # m du/dt = -c u^2 with u = W - v_east: u(t) = W / (1 + c W t / m)
    t = steps * p.cfg.dt
    assert p.state.velocity[1] == pytest.approx(W - W / (1.0 + 0.05 * W * t / af.mass), rel=1e-6)
    assert abs(p.state.velocity[0]) < 1e-12 and abs(p.state.velocity[2]) < 1e-9
    assert p.wind == (0.0, W, 0.0)


def test_turbulence_and_gusts_move_the_plant_and_the_plant_samples_the_field():
    af = _draggy(0.05)
    turb, gusts = TurbulenceConfig(8.0, 2), (Gust(0.5, 1.0, (0.0, 0.0, -3.0)),)
    p = _weightless(af, wind=(4.0, 0.0, 0.0), turbulence=turb, gusts=gusts)
    still = _weightless(af, wind=(4.0, 0.0, 0.0))
    field = WindField((4.0, 0.0, 0.0), turb, gusts, p.cfg.dt)
    for _ in range(500):
        v, alt = p.state.velocity, -p.state.position[2]
        expect = field.wind(p.time, alt, math.sqrt((v[0] - 4.0) ** 2 + v[1] ** 2 + v[2] ** 2))
        p.step(STOP)
        still.step(STOP)
        assert p.wind == expect  # the plant's wind of this step is the field's sample, at its altitude and airspeed
    assert p.state.velocity != still.state.velocity
    assert p.state.position[2] < still.state.position[2] - 0.05  # the up gust (D = -3 m/s) lifted it


def test_mean_wind_alone_takes_the_constant_path_bit_for_bit():
    af = _draggy(0.05)
    const = _weightless(af, wind=(3.0, -1.0, 0.5))
    # a field that adds nothing (W20 = 0, a zero gust) gives the same floats as the constant wind
    field = _weightless(
        af, wind=(3.0, -1.0, 0.5), turbulence=TurbulenceConfig(0.0), gusts=(Gust(0.0, 100.0, (0.0, 0.0, 0.0)),)
    )
    assert const._wind_field is None
    for _ in range(300):
        const.step(STOP)
        field.step(STOP)
    assert const.state == field.state


def test_wind_turbulence_or_gusts_without_drag_are_refused():
    af = load_airframe()
    for cfg in (
        PlantConfig(wind=(5.0, 0.0, 0.0)),
        PlantConfig(turbulence=TurbulenceConfig(3.0)),
        PlantConfig(gusts=(Gust(1.0, 1.0, (1.0, 0.0, 0.0)),)),
    ):
        with pytest.raises(ValueError, match="drag_coefficient"):
            Plant(af, cfg)
    Plant(af, PlantConfig(turbulence=TurbulenceConfig(0.0)))  # W20 = 0 is still air
    check_wind_acts(0.04, "x", (5.0, 0.0, 0.0), TurbulenceConfig(3.0), ())


def _parse(add, argv):
    p = argparse.ArgumentParser()
    add(p)
    return p.parse_args(argv)


@pytest.mark.parametrize(
    "argv, option",
    [
        (["--wind", "1,2"], "--wind"),
        (["--wind", "1,a,0"], "--wind"),
        (["--wind", "inf,0,0"], "--wind"),
        (["--turbulence", "hurricane"], "--turbulence"),
        (["--turbulence", "-3"], "--turbulence"),
        (["--gust", "1,2,3"], "--gust"),
        (["--gust", "1,-2,0,0,0"], "--gust"),
        (["--drag-coefficient", "-0.1"], "--drag-coefficient"),
        (["--wind-seed", "x"], "--wind-seed"),
    ],
)
def test_bad_wind_options_are_refused_naming_the_option(argv, option, capsys):
    for add in (bridge.add_arguments, launcher.add_arguments):
        with pytest.raises(SystemExit) as exc:
            _parse(add, argv)
        assert exc.value.code == 2
        assert f"argument {option}" in capsys.readouterr().err


def test_trisitl_run_passes_the_wind_to_the_plant_exactly():
    args = _parse(
        launcher.add_arguments,
        [
            "--wind=-1.5,2,0.1",
            "--turbulence",
            "moderate",
            "--gust",
            "2,1,0,3,0",
            "--gust",
            "5,2.5,1,0,0",
            "--wind-seed",
            "7",
            "--drag-coefficient",
            "0.04",
        ],
    )
    plant_argv = launcher.commands(args)[0]
    got = _parse(bridge.add_arguments, plant_argv[plant_argv.index("plant") + 1 :])
    assert bridge.wind_settings(got) == bridge.wind_settings(args)
    mean, turb, gusts = bridge.wind_settings(got, seed=99)
    assert mean == (-1.5, 2.0, 0.1) and turb == TurbulenceConfig(30 * KNOT, 7) and len(gusts) == 2
    assert got.drag_coefficient == 0.04
    assert bridge.wind_settings(_parse(bridge.add_arguments, ["--turbulence", "light", "--seed", "5"]), 5)[1].seed == 5
    assert options.wind_argv(_parse(launcher.add_arguments, [])) == []  # still air: the plant's command line as before


def test_trisitl_run_refuses_wind_without_drag_before_starting(capsys):
    args = _parse(launcher.add_arguments, ["--wind", "3,0,0"])
    assert launcher.run(args) == 2
    assert "drag_coefficient" in capsys.readouterr().err


def test_trisitl_paper_refuses_wind_on_the_drag_free_airframe(tmp_path, capsys):
    from trisitl.cli import main

    assert main(["paper", "--out", str(tmp_path / "p"), "--gust", "1,1,0,2,0"]) == 2
    err = capsys.readouterr().err
    assert "--drag-coefficient" in err and "drag_coefficient" in err
    assert not (tmp_path / "p").exists()


def test_the_paper_hover_without_integrator_stands_off_downwind_by_the_drag():
    from trisitl.paper import PaperSettings, run_case

    af, W = _draggy(0.04), 3.0
    log = run_case(af, "hover", 0.0, PaperSettings(duration_s=12.0, wind=(W, 0.0, 0.0)))
    # k_x e_x = c_d W^2 / m (Table 2's k_x = 5.6): the drag is a constant force only the integrator cancels
    assert log.position_error[-1][0] == pytest.approx(0.04 * W * W / (af.mass * 5.6), rel=2e-3)


def test_the_plant_process_core_takes_the_wind_options():
    args = _parse(
        bridge.add_arguments,
        [
            "--wind",
            "0,5,0",
            "--drag-coefficient",
            "0.05",
            "--turbulence",
            "light",
            "--gust",
            "0.5,0.5,0,0,-2",
            "--wind-seed",
            "3",
            "--seed",
            "8",
        ],
    )
    mean, turbulence, gusts = bridge.wind_settings(args, args.seed)
    assert turbulence.seed == 3
    af = bridge.with_drag(load_airframe(args.airframe), args)
    core = bridge.PlantCore(
        af, wind=mean, turbulence=turbulence, gusts=gusts, state=RigidBodyState(position=(0.0, 0.0, -50.0))
    )
    for _ in range(250):
        core.advance()
    assert core.plant.cfg.turbulence == TurbulenceConfig(15 * KNOT, 3) and core.plant.cfg.gusts == gusts
    assert core.plant.state.velocity[1] > 0.5  # falling, it drifts east with the wind
    with pytest.raises(ValueError, match="drag_coefficient"):
        bridge.PlantCore(load_airframe(), wind=mean)


def test_ground_truth_airspeed_is_the_speed_through_the_air():
    af = _draggy(0.05)
    core = bridge.PlantCore(af, wind=(0.0, 6.0, 0.0))  # at rest on the ground in a 6 m/s wind
    sq = core.messages()[-2]
    assert sq.get_type() == "HIL_STATE_QUATERNION"
    assert (sq.vx, sq.vy, sq.vz) == (0, 0, 0) and sq.true_airspeed == sq.ind_airspeed == 600
    assert bridge.PlantCore(af).messages()[-2].true_airspeed == 0
