import subprocess
import sys

import pytest

from trisitl_foundation.airframe import AirframeError, load_airframe

from conftest import GOOD_AIRFRAME_TOML

GOOD = GOOD_AIRFRAME_TOML


def test_shipped_airframe_has_table_1(airframe):
    assert airframe.mass == 1.12 and airframe.g == 9.81
    assert airframe.c_T == 1.4865e-7 and airframe.c_Q == 2.9250e-9
    assert airframe.J == ((0.0095, 0.0, 0.0), (0.0, 0.0095, 0.0), (0.0, 0.0, 0.0186))
    assert (airframe.l1, airframe.l2, airframe.l3) == (0.35, 0.35, 0.35)
    assert airframe.k == pytest.approx(0.019677, abs=1e-6)


def test_good_file_loads(tmp_path):
    p = tmp_path / "good.toml"
    p.write_text(GOOD)
    af = load_airframe(p)
    assert af.actuators.rotor_speed_max == 9000.0
    assert af.drag_coefficient == 0.0


@pytest.mark.parametrize(
    "edit, key",
    [
        (lambda s: s.replace("mass = 1.12\n", ""), "mass"),
        (lambda s: s.replace("c_T = 1.4865e-7", 'c_T = "big"'), "c_T"),
        (lambda s: s.replace("l3 = 0.35", "l3 = -0.35"), "l3"),
        (lambda s: s.replace("J = [[0.0095, 0, 0], [0, 0.0095, 0], [0, 0, 0.0186]]", "J = [1, 2, 3]"), "J"),
        (
            lambda s: s.replace(
                "J = [[0.0095, 0, 0], [0, 0.0095, 0], [0, 0, 0.0186]]",
                "J = [[0.0095, 0.1, 0], [0, 0.0095, 0], [0, 0, 0.0186]]",
            ),
            "J",
        ),
        (lambda s: s.replace("servo_rate_max = 13.09\n", ""), "servo_rate_max"),
        (lambda s: s.replace("rotor_speed_max = 9000.0", "rotor_speed_max = nan"), "rotor_speed_max"),
        (lambda s: s.replace("servo_angle_max = 0.6981", "servo_angle_max = 2.0"), "servo_angle_max"),
        (lambda s: s.split("[actuators]")[0], "actuators"),
    ],
)
def test_bad_file_names_key_and_file(tmp_path, edit, key):
    p = tmp_path / "bad.toml"
    p.write_text(edit(GOOD))
    with pytest.raises(AirframeError) as exc:
        load_airframe(p)
    msg = str(exc.value)
    assert key in msg and str(p) in msg


def test_not_toml_and_missing_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("mass = = 3\n")
    with pytest.raises(AirframeError, match="not valid TOML"):
        load_airframe(p)
    with pytest.raises(AirframeError, match="cannot read"):
        load_airframe(tmp_path / "nope.toml")


def test_cli_reports_bad_airframe(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(GOOD.replace("mass = 1.12\n", ""))
    r = subprocess.run(
        [sys.executable, "-m", "trisitl.cli", "paper", "--out", str(tmp_path / "o"), "--airframe", str(p)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2
    assert "'mass'" in r.stderr and str(p) in r.stderr
