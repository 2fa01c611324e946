"""Run presets: one place for what each preset means to each process.

- ``default``: what a real flight would use: controller at 250 Hz on every
  IMU sample, exact closed-form resolver, motor lag and servo slew on,
  sensors at PX4's 250 Hz with the data-sheet error models (``default``),
  the EKF estimating the state.
- ``paper``: Table 2 of the paper: controller at 60 Hz, Newton-Raphson with
  12 iterations per input, ideal actuators, ideal sensors, ground-truth
  state. The plant runs at 240 Hz so the 60 Hz controller sees every fourth
  sample exactly.

Preset parameter values hold for the run they are given to; they are not
written to the parameter file (values a user sets over PARAM_SET are).
"""

from __future__ import annotations

PRESETS: dict[str, dict] = {
    "default": {
        "plant": {"rate": 250.0, "ideal_actuators": False, "sensor_noise": "default"},
        "params": {},
    },
    "paper": {
        "plant": {"rate": 240.0, "ideal_actuators": True, "sensor_noise": "off"},
        "params": {
            "TRI_CTRL_RATE": 60.0,
            "TRI_RESOLVER": 1,
            "TRI_NR_ITER": 12,
            "TRI_ALLOC_MODEL": 0,
            "TRI_ESTIMATOR": 0,
            "TRI_RATES_TAU": 0.15,
            "TRI_MIS_REF": 1,
        },
    },
}


def preset(name: str) -> dict:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {', '.join(PRESETS)}")
    return PRESETS[name]
