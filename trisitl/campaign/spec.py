"""Campaign specs (TOML): what to fly, what varies, and how each trial's values are drawn.

Pure: a spec is parsed from text (the mission file it names read once, here,
so workers need no files) and :func:`sample` maps (spec, trial index) to the
trial's values and seed with numpy's SeedSequence. Nothing here knows of
processes, clocks or the flight code. docs/campaigns.md is the reference.

Every value in the sections ``airframe``, ``belief``, ``gains``, ``initial``,
``wind`` and ``sensors`` is either fixed (a number or a string) or a
distribution, a table with exactly one of::

    { uniform = [low, high] }      { normal = [mean, sd] }   (optional clip = [low, high])
    { log_uniform = [low, high] }  { choice = [a, b, ...] }  { grid = [a, b, ...] }
    { grid = { start = a, stop = b, num = n } }

Grid keys span the Cartesian product (last key, in name order, fastest); a
campaign with grids has that many trials unless ``campaign.trials`` says
otherwise (trial ``i`` flies grid point ``i mod product``). Random draws come
from one stream per (spec seed, trial index, key), so adding a key leaves the
others' draws as they were.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


class SpecError(ValueError):
    """A spec that cannot run; the message names the key."""


SCENARIOS = ("paper_hover", "paper_trajectory", "mission", "offboard_step")
PAPER_SCENARIOS = ("paper_hover", "paper_trajectory")
DIST_KINDS = ("uniform", "normal", "log_uniform", "choice", "grid")


@dataclass(frozen=True)
class Key:
    """A value a spec may set or vary: its type and the range it must stay in."""

    type: str  # "float", "int" or "str"
    lo: float = -math.inf
    hi: float = math.inf
    open_lo: bool = False  # lo itself not allowed (> lo)
    choices: tuple[str, ...] | None = None
    doc: str = ""


_POS: dict[str, Any] = dict(lo=0.0, open_lo=True)
AIRFRAME_KEYS = {
    "mass": Key("float", **_POS, doc="kg"),
    "Jxx": Key("float", **_POS, doc="kg m^2, inertia about body x"),
    "Jyy": Key("float", **_POS, doc="kg m^2"),
    "Jzz": Key("float", **_POS, doc="kg m^2"),
    "inertia_scale": Key("float", **_POS, doc="multiplies the whole J (after Jxx/Jyy/Jzz)"),
    "cg_x": Key("float", -0.2, 0.2, doc="m, body FRD: the true centre of gravity from the arms' origin (truth only)"),
    "cg_y": Key("float", -0.2, 0.2, doc="m"),
    "cg_z": Key("float", -0.2, 0.2, doc="m"),
    "c_T": Key("float", **_POS, doc="N / rpm^2"),
    "c_Q": Key("float", **_POS, doc="N m / rpm^2"),
    "l1": Key("float", **_POS, doc="m, tail arm"),
    "l2": Key("float", **_POS, doc="m"),
    "l3": Key("float", **_POS, doc="m"),
    "drag_coefficient": Key("float", 0.0, doc="N s^2/m^2"),
}
BELIEF_KEYS = {k: v for k, v in AIRFRAME_KEYS.items() if not k.startswith("cg_")}
GAIN_KEYS = {
    "k_x": Key("float", **_POS),
    "k_v": Key("float", **_POS),
    "k_i": Key("float", 0.0),
    "k_R": Key("float", **_POS),
    "k_Omega": Key("float", **_POS),
    "chi_max": Key("float", **_POS, doc="m s, integrator saturation"),
    "rates_tau": Key("float", 0.0, doc="s, Omega_d filter"),
}
INITIAL_KEYS = {k: Key("float", doc="m (NED), from the reference's start") for k in ("x", "y", "z")}
INITIAL_KEYS |= {k: Key("float", doc="m/s") for k in ("vx", "vy", "vz")}
INITIAL_KEYS |= {k: Key("float", -179.0, 179.0, doc="deg") for k in ("roll_deg", "pitch_deg", "yaw_deg")}
INITIAL_KEYS |= {k: Key("float", doc="rad/s, body") for k in ("p", "q", "r")}
WIND_KEYS = {
    "speed": Key("float", 0.0, 40.0, doc="m/s, horizontal mean wind"),
    "direction_deg": Key("float", -360.0, 360.0, doc="deg, where the mean wind comes from (0 = from north)"),
    "mean_n": Key("float", -40.0, 40.0, doc="m/s, NED mean wind added to speed/direction"),
    "mean_e": Key("float", -40.0, 40.0),
    "mean_d": Key("float", -10.0, 10.0),
    "turbulence_w20": Key("float", 0.0, 40.0, doc="m/s, wind speed at 20 ft setting the Dryden intensity"),
    "seed": Key("int", 0.0, 2.0**63, doc="turbulence seed (default: the trial's seed)"),
}
SENSOR_KEYS = {
    "estimator": Key("str", choices=("groundtruth", "ekf")),
    "noise": Key("str", doc="off, default, m9n or a noise file (with the EKF)"),
    "seed": Key("int", 0.0, 2.0**63, doc="sensor-noise seed (default: the trial's seed)"),
}
SECTIONS = {
    "airframe": AIRFRAME_KEYS,
    "belief": BELIEF_KEYS,
    "gains": GAIN_KEYS,
    "initial": INITIAL_KEYS,
    "wind": WIND_KEYS,
    "sensors": SENSOR_KEYS,
}
NOT_GAINS = {
    "c1": "c1 and c2 are the Lyapunov function's constants (eq 23-26), not controller gains: the gain "
    "check searches them for each gain set, and the report draws its region"
}
NOT_GAINS["c2"] = NOT_GAINS["c1"]

SCENARIO_KEYS = {
    "kind",
    "duration_s",
    "mission",
    "step",
    "altitude_m",
    "hold_s",
    "lost_tilt_deg",
    "lost_error_m",
    "resolver",
    "exact_model",
    "record_hz",
}
CAMPAIGN_KEYS = {"name", "seed", "trials", "airframe_file"}
TOP_KEYS = {"campaign", "scenario", *SECTIONS}


@dataclass(frozen=True)
class Dist:
    kind: str  # fixed, uniform, normal, log_uniform, choice, grid
    values: tuple = ()  # fixed: (v,); uniform/log_uniform/normal: params; choice/grid: the values
    clip: tuple[float, float] | None = None


@dataclass(frozen=True)
class Scenario:
    kind: str
    duration_s: float  # paper: flight length; mission / offboard step: the timeout
    mission_text: str = ""  # the mission file's text (kind = mission)
    mission_name: str = ""
    step: tuple[float, float, float] = (5.0, 0.0, 0.0)  # offboard: NED step from the hover point, m
    altitude_m: float = 2.5  # offboard: takeoff altitude
    hold_s: float = 8.0  # offboard: time flown after the step
    lost_tilt_deg: float = 80.0  # tilt beyond which a flight counts as lost control
    lost_error_m: float = 5.0  # position error beyond which it does (paper scenarios)
    resolver: str = "newton"
    exact_model: bool = True
    record_hz: float = 10.0  # the trajectory kept for the report's envelope


@dataclass(frozen=True)
class CampaignSpec:
    name: str
    seed: int
    trials: int
    scenario: Scenario
    vary: dict[str, Dist]  # "section.key" -> Dist (fixed values included)
    belief_is_truth: bool = False
    airframe_text: str = ""  # a nominal airframe file's text ("" = the shipped paper vehicle)
    airframe_source: str = ""
    source: str = "<spec>"
    grid_keys: tuple[str, ...] = field(default=())

    @property
    def varied(self) -> list[str]:
        """Keys that change from trial to trial (in name order)."""
        return sorted(k for k, d in self.vary.items() if d.kind != "fixed")

    @property
    def grid_size(self) -> int:
        return int(np.prod([len(self.vary[k].values) for k in self.grid_keys])) if self.grid_keys else 1


def _where(section: str, key: str) -> str:
    return f"{section}.{key}" if key else section


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_value(name: str, key: Key, v, what: str = "value"):
    if key.type == "str":
        if not isinstance(v, str):
            raise SpecError(f"{name}: {what} must be a string, got {v!r}")
        if key.choices is not None and v not in key.choices:
            raise SpecError(f"{name}: {what} {v!r} is not one of {', '.join(key.choices)}")
        return v
    if not _is_number(v) or not math.isfinite(v):
        raise SpecError(f"{name}: {what} must be a finite number, got {v!r}")
    if key.type == "int" and not (isinstance(v, int) or float(v).is_integer()):
        raise SpecError(f"{name}: {what} must be an integer, got {v!r}")
    if v < key.lo or (key.open_lo and v == key.lo) or v > key.hi:
        lo = f"{'>' if key.open_lo else '>='} {key.lo:g}" if key.lo > -math.inf else ""
        hi = f"<= {key.hi:g}" if key.hi < math.inf else ""
        raise SpecError(f"{name}: {what} {v!r} is out of bounds (must be {' and '.join(x for x in (lo, hi) if x)})")
    return int(v) if key.type == "int" else float(v)


def _pair(name: str, kind: str, v) -> tuple[float, float]:
    if not (isinstance(v, list) and len(v) == 2 and all(_is_number(x) and math.isfinite(x) for x in v)):
        raise SpecError(f"{name}: {kind} must be [two numbers], got {v!r}")
    return float(v[0]), float(v[1])


def parse_dist(name: str, key: Key, raw) -> Dist:
    """A fixed value or a one-key distribution table; refusals name the key."""
    if not isinstance(raw, dict):
        return Dist("fixed", (_check_value(name, key, raw),))
    kinds = [k for k in raw if k in DIST_KINDS]
    extra = [k for k in raw if k not in DIST_KINDS and k != "clip"]
    if extra:
        raise SpecError(
            f"{name}: unknown distribution key {extra[0]!r} (one of {', '.join(DIST_KINDS)}, plus clip for normal)"
        )
    if len(kinds) != 1:
        raise SpecError(f"{name}: a distribution is a table with exactly one of {', '.join(DIST_KINDS)}, got {raw!r}")
    kind = kinds[0]
    v = raw[kind]
    if "clip" in raw and kind != "normal":
        raise SpecError(f"{name}: clip is only for normal")
    if kind in ("choice", "grid"):
        if kind == "grid" and isinstance(v, dict):
            if set(v) != {"start", "stop", "num"}:
                raise SpecError(f"{name}: grid table needs exactly start, stop, num, got {sorted(v)}")
            if not (isinstance(v["num"], int) and not isinstance(v["num"], bool) and v["num"] >= 1):
                raise SpecError(f"{name}: grid num must be an integer >= 1, got {v['num']!r}")
            lo, hi = _pair(name, "grid start/stop", [v["start"], v["stop"]])
            v = [float(x) for x in np.linspace(lo, hi, v["num"])]
        if not (isinstance(v, list) and v):
            raise SpecError(f"{name}: {kind} must be a non-empty list, got {v!r}")
        return Dist(kind, tuple(_check_value(name, key, x, f"{kind} value") for x in v))
    if key.type != "float":
        raise SpecError(
            f"{name}: {kind} needs a number key; "
            f"{name} is {'a string' if key.type == 'str' else 'an integer'} (use choice)"
        )
    a, b = _pair(name, kind, v)
    if kind in ("uniform", "log_uniform"):
        if not a < b:
            raise SpecError(f"{name}: {kind} needs low < high, got [{a}, {b}]")
        if kind == "log_uniform" and a <= 0.0:
            raise SpecError(f"{name}: log_uniform needs low > 0, got {a}")
        _check_value(name, key, a, f"{kind} low")
        _check_value(name, key, b, f"{kind} high")
        return Dist(kind, (a, b))
    # normal: the mean and clip (or mean +- 5 sd) inside the key's bounds
    if not b > 0.0:
        raise SpecError(f"{name}: normal needs sd > 0, got {b}")
    _check_value(name, key, a, "normal mean")
    clip = None
    if "clip" in raw:
        clip = _pair(name, "clip", raw["clip"])
        if not clip[0] < clip[1]:
            raise SpecError(f"{name}: clip needs low < high, got {list(clip)}")
        _check_value(name, key, clip[0], "clip low")
        _check_value(name, key, clip[1], "clip high")
    else:
        for x, what in ((a - 5 * b, "normal mean - 5 sd"), (a + 5 * b, "normal mean + 5 sd")):
            try:
                _check_value(name, key, x, what)
            except SpecError as exc:
                raise SpecError(f"{exc}; give clip = [low, high]") from None
    return Dist(kind, (a, b), clip)


def _support(d: Dist) -> tuple[float, float]:
    if d.kind in ("fixed", "choice", "grid"):
        return min(d.values), max(d.values)
    if d.kind == "normal":
        return d.clip if d.clip else (d.values[0] - 5 * d.values[1], d.values[0] + 5 * d.values[1])
    return d.values


def parse_spec(text: str, source: str = "<spec>", base: Path | None = None, nominal_drag: float = 0.0) -> CampaignSpec:
    """Parse and check a spec; ``base`` is where relative files (mission, airframe) are looked up.
    ``nominal_drag`` is the nominal airframe's drag coefficient (for the wind refusal) when the
    spec names no airframe file."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{source}: not valid TOML: {exc}") from None
    return spec_from_tables(data, source, base, nominal_drag)


def spec_from_tables(
    data: dict, source: str = "<spec>", base: Path | None = None, nominal_drag: float = 0.0
) -> CampaignSpec:
    """:func:`parse_spec` on the tables of a spec already read (``tomllib.loads``'s dict), with the
    same checks and refusals: for whoever builds a spec's tables itself (trisitl.rl's episodes)."""
    for k in data:
        if k not in TOP_KEYS:
            raise SpecError(f"{source}: unknown key {k!r} (sections: {', '.join(sorted(TOP_KEYS))})")
        if not isinstance(data[k], dict):
            raise SpecError(f"{source}: {k} must be a table")
    camp = data.get("campaign", {})
    for k in camp:
        if k not in CAMPAIGN_KEYS:
            raise SpecError(f"{source}: unknown key campaign.{k} (one of {', '.join(sorted(CAMPAIGN_KEYS))})")
    seed = camp.get("seed", 0)
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
        raise SpecError(f"{source}: campaign.seed must be an integer >= 0, got {seed!r}")
    name = camp.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise SpecError(f"{source}: campaign.name must be a string")
    base = base or Path(".")
    airframe_text, airframe_source = "", ""
    if "airframe_file" in camp:
        path = base / str(camp["airframe_file"])
        try:
            airframe_text, airframe_source = path.read_text(encoding="utf-8"), str(camp["airframe_file"])
        except OSError as exc:
            raise SpecError(f"{source}: campaign.airframe_file {path}: {exc.strerror or exc}") from None
        try:
            from trisitl_foundation.airframe import AirframeError, parse_airframe

            nominal_drag = parse_airframe(tomllib.loads(airframe_text), airframe_source).drag_coefficient
        except (AirframeError, tomllib.TOMLDecodeError) as exc:
            raise SpecError(f"{source}: campaign.airframe_file: {exc}") from None

    scenario = _parse_scenario(data.get("scenario"), source, base)

    vary: dict[str, Dist] = {}
    belief_is_truth = False
    for section, keys in SECTIONS.items():
        table = dict(data.get(section, {}))
        if section == "wind" and "mean" in table:  # mean = [n, e, d]: the three components, fixed
            mean = table.pop("mean")
            if not (isinstance(mean, list) and len(mean) == 3 and all(_is_number(x) for x in mean)):
                raise SpecError(f"{source}: wind.mean must be [n, e, d] in m/s, got {mean!r}")
            for axis, x in zip("ned", mean):
                if f"mean_{axis}" in table:
                    raise SpecError(f"{source}: wind.mean and wind.mean_{axis} at once")
                table[f"mean_{axis}"] = x
        for k, raw in table.items():
            name_k = _where(section, k)
            if section == "belief" and k == "same_as_truth":
                if not isinstance(raw, bool):
                    raise SpecError(f"{source}: belief.same_as_truth must be true or false, got {raw!r}")
                belief_is_truth = raw
                continue
            if section == "gains" and k in NOT_GAINS:
                raise SpecError(f"{source}: gains.{k}: {NOT_GAINS[k]}")
            if k not in keys:
                raise SpecError(
                    f"{source}: unknown key {name_k} (one of {', '.join(keys)}"
                    f"{', same_as_truth' if section == 'belief' else ''})"
                )
            try:
                vary[name_k] = parse_dist(name_k, keys[k], raw)
            except SpecError as exc:
                raise SpecError(f"{source}: {exc}") from None
    if belief_is_truth and any(k.startswith("belief.") for k in vary):
        raise SpecError(
            f"{source}: belief.same_as_truth = true and belief values at once: "
            f"{', '.join(k for k in vary if k.startswith('belief.'))}"
        )
    if scenario.kind not in PAPER_SCENARIOS:
        bad = [k for k in vary if k.startswith("initial.")]
        if bad:
            raise SpecError(
                f"{source}: {bad[0]}: the initial state is for the paper scenarios "
                f"(scenario.kind = {scenario.kind} starts on the ground at home)"
            )
    # wind needs drag: the plant refuses wind it cannot feel
    wind_set = [
        k
        for k in ("wind.speed", "wind.mean_n", "wind.mean_e", "wind.mean_d", "wind.turbulence_w20")
        if k in vary and _support(vary[k]) != (0.0, 0.0)
    ]
    if wind_set:
        drag = vary.get("airframe.drag_coefficient")
        lo = _support(drag)[0] if drag is not None else nominal_drag
        if lo <= 0.0:
            raise SpecError(
                f"{source}: {', '.join(wind_set)} set but airframe.drag_coefficient is "
                f"{'0 in the nominal airframe' if drag is None else 'allowed to be 0'}: wind acts only "
                "through drag (set airframe.drag_coefficient > 0)"
            )
    if "wind.turbulence_w20" in vary and _support(vary["wind.turbulence_w20"])[1] > 0.0:
        from trisitl.campaign.trials import turbulence_available

        if not turbulence_available():
            raise SpecError(
                f"{source}: wind.turbulence_w20: this build's plant has no turbulence model (sitl_plant/wind.py)"
            )
    grid_keys = tuple(sorted(k for k, d in vary.items() if d.kind == "grid"))
    grid = int(np.prod([len(vary[k].values) for k in grid_keys])) if grid_keys else 0
    trials = camp.get("trials", grid or None)
    if trials is None:
        raise SpecError(f"{source}: campaign.trials missing (needed when nothing is a grid)")
    if not (isinstance(trials, int) and not isinstance(trials, bool) and trials >= 1):
        raise SpecError(f"{source}: campaign.trials must be an integer >= 1, got {trials!r}")
    return CampaignSpec(
        name, seed, trials, scenario, vary, belief_is_truth, airframe_text, airframe_source, source, grid_keys
    )


def _parse_scenario(sc, source: str, base: Path) -> Scenario:
    if sc is None:
        raise SpecError(f"{source}: missing table [scenario] (kind = {' | '.join(SCENARIOS)})")
    for k in sc:
        if k not in SCENARIO_KEYS:
            raise SpecError(f"{source}: unknown key scenario.{k} (one of {', '.join(sorted(SCENARIO_KEYS))})")
    kind = sc.get("kind")
    if kind not in SCENARIOS:
        raise SpecError(f"{source}: scenario.kind must be one of {', '.join(SCENARIOS)}, got {kind!r}")
    out: dict[str, Any] = {}
    defaults = {"duration_s": 40.0 if kind in PAPER_SCENARIOS else 300.0 if kind == "mission" else 60.0}
    for k, lo in (
        ("duration_s", 0.0),
        ("altitude_m", 0.0),
        ("hold_s", 0.0),
        ("lost_tilt_deg", 0.0),
        ("lost_error_m", 0.0),
        ("record_hz", 0.0),
    ):
        if k in sc:
            v = sc[k]
            if not (_is_number(v) and math.isfinite(v) and v > lo):
                raise SpecError(f"{source}: scenario.{k} must be a number > {lo:g}, got {v!r}")
            out[k] = float(v)
    out.setdefault("duration_s", defaults["duration_s"])
    if "lost_tilt_deg" in out and out["lost_tilt_deg"] > 180.0:
        raise SpecError(f"{source}: scenario.lost_tilt_deg must be <= 180, got {out['lost_tilt_deg']}")
    if "step" in sc:
        v = sc["step"]
        if not (isinstance(v, list) and len(v) == 3 and all(_is_number(x) and math.isfinite(x) for x in v)):
            raise SpecError(f"{source}: scenario.step must be [n, e, d] metres, got {v!r}")
        out["step"] = tuple(float(x) for x in v)
    if "resolver" in sc:
        if sc["resolver"] not in ("newton", "closed_form"):
            raise SpecError(f"{source}: scenario.resolver must be newton or closed_form, got {sc['resolver']!r}")
        out["resolver"] = sc["resolver"]
    if "exact_model" in sc:
        if not isinstance(sc["exact_model"], bool):
            raise SpecError(f"{source}: scenario.exact_model must be true or false")
        out["exact_model"] = sc["exact_model"]
    only = {"mission": ("mission",), "offboard_step": ("step", "altitude_m", "hold_s")}
    for k in ("mission", "step", "altitude_m", "hold_s"):
        if k in sc and k not in only.get(kind, ()):
            raise SpecError(f"{source}: scenario.{k} does not apply to scenario.kind = {kind}")
    if kind == "mission":
        if "mission" not in sc or not isinstance(sc["mission"], str):
            raise SpecError(f"{source}: scenario.mission (a .plan or QGC WPL file) missing for kind = mission")
        path = base / sc["mission"]
        from gcs_scripts.mission_files import MissionFileError, read_mission

        try:
            read_mission(path)
            out["mission_text"] = path.read_text(encoding="utf-8")
        except (MissionFileError, OSError) as exc:
            raise SpecError(f"{source}: scenario.mission: {exc}") from None
        out["mission_name"] = Path(sc["mission"]).name
    return Scenario(kind=kind, **out)


def load_spec(path: str | Path) -> CampaignSpec:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise SpecError(f"{p}: cannot read the spec: {exc.strerror or exc}") from None
    return parse_spec(text, str(p), p.parent)


# ---------------------------------------------------------------- sampling
def trial_seed(spec: CampaignSpec, index: int) -> int:
    """The trial's own seed (sensor noise, turbulence unless the spec fixes them)."""
    return int(np.random.SeedSequence(spec.seed, spawn_key=(index,)).generate_state(2, np.uint64)[0] >> np.uint64(1))


def _rng(spec: CampaignSpec, index: int, key: str) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(index, zlib.crc32(key.encode()))))


def sample(spec: CampaignSpec, index: int) -> dict:
    """The values of trial ``index`` ("section.key" -> value) and its "seed": a pure function."""
    if not (0 <= index < spec.trials):
        raise IndexError(f"trial {index} outside 0..{spec.trials - 1}")
    values: dict = {}
    g = index % spec.grid_size
    for k in reversed(spec.grid_keys):  # mixed radix, the last key fastest
        vals = spec.vary[k].values
        g, r = divmod(g, len(vals))
        values[k] = vals[r]
    for k in sorted(spec.vary):
        d = spec.vary[k]
        if d.kind == "fixed":
            values[k] = d.values[0]
        elif d.kind == "grid":
            continue
        else:
            rng = _rng(spec, index, k)
            if d.kind == "uniform":
                values[k] = float(rng.uniform(*d.values))
            elif d.kind == "log_uniform":
                values[k] = float(math.exp(rng.uniform(math.log(d.values[0]), math.log(d.values[1]))))
            elif d.kind == "normal":
                x = float(rng.normal(*d.values))
                lo, hi = _support(d)
                values[k] = min(max(x, lo), hi)
            else:  # choice
                values[k] = d.values[int(rng.integers(len(d.values)))]
    values["seed"] = trial_seed(spec, index)
    return {k: values[k] for k in sorted(values)}


# ------------------------------------------------------- stored with the results
def spec_to_json(spec: CampaignSpec) -> dict:
    """The whole spec (mission and airframe text included) as JSON: a results folder can replay it."""
    d = dataclasses.asdict(spec)
    d["vary"] = {
        k: {"kind": v.kind, "values": list(v.values), "clip": list(v.clip) if v.clip else None}
        for k, v in spec.vary.items()
    }
    return d


def spec_from_json(d: dict) -> CampaignSpec:
    d = dict(d)
    sc = dict(d.pop("scenario"))
    sc["step"] = tuple(sc["step"])
    vary = {
        k: Dist(v["kind"], tuple(v["values"]), tuple(v["clip"]) if v["clip"] else None)
        for k, v in d.pop("vary").items()
    }
    return CampaignSpec(scenario=Scenario(**sc), vary=vary, grid_keys=tuple(d.pop("grid_keys")), **d)


def key_type(name: str) -> str:
    """'float', 'int' or 'str' for a sampled column ("section.key" or "seed")."""
    if name == "seed":
        return "int"
    section, key = name.split(".", 1)
    return SECTIONS[section][key].type
