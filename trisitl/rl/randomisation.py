"""Domain randomisation in the campaign spec language: every episode is one trial of a spec.

The randomisation is written as a campaign spec without its ``[scenario]`` (docs/campaigns.md):
the tables ``[airframe]``, ``[belief]``, ``[gains]``, ``[wind]``, ``[sensors]`` and ``[initial]``,
each value fixed or a distribution, and optionally ``[campaign]`` (``seed``, ``trials``, ``name``,
``airframe_file``). The environment adds the scenario it is (``paper_hover`` or
``paper_trajectory``, its episode length and its loss-of-control limits) and parses the whole with
:func:`trisitl.campaign.spec.spec_from_tables`: the checks, the refusals and their messages are the
campaign's. An episode flies trial ``i``, drawn from the environment's generator among
``0..trials-1`` (``trials`` default 10^9): its values are :func:`~trisitl.campaign.spec.sample`'s
for ``i`` (seeded by the spec's seed and ``i`` alone) and its flight
:func:`~trisitl.campaign.trials.setup`'s. So ``trisitl campaign replay`` flies the same draw
(:func:`write_replay`): the paper's controller on the same vehicle, gains, wind, sensors and
initial state, with the paper's figures.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass
from pathlib import Path

from trisitl.campaign.spec import CampaignSpec, SpecError, sample, spec_from_tables, spec_to_json
from trisitl.campaign.trials import TrialSetup, setup

DEFAULT_TRIALS = 10**9
REDRAWS = 100  # trials whose airframe cannot lift itself are skipped, at most this many in a row


@dataclass(frozen=True)
class Episode:
    trial: int
    values: dict  # "section.key" -> value, and "seed": sample(spec, trial)
    setup: TrialSetup
    skipped: tuple[str, ...] = ()  # the trials drawn before it whose airframe could not fly, and why


def _tables(randomise) -> tuple[dict, str, Path | None]:
    """(tables, source, base folder) of None, a TOML file (a Path, or a str naming a .toml file),
    TOML text or a dict of tables."""
    if randomise is None:
        return {}, "<randomise>", None
    if isinstance(randomise, dict):
        return dict(randomise), "<randomise>", None
    if isinstance(randomise, str) and "\n" not in randomise and randomise.strip().endswith(".toml"):
        randomise = Path(randomise.strip())
    if isinstance(randomise, Path):
        try:
            text = randomise.read_text(encoding="utf-8")
        except OSError as exc:
            raise SpecError(f"{randomise}: cannot read the spec: {exc.strerror or exc}") from None
        source, base = str(randomise), randomise.parent
    elif isinstance(randomise, str):
        text, source, base = randomise, "<randomise>", None
    else:
        raise SpecError(f"randomise must be a TOML file, TOML text or a dict of tables, got {type(randomise).__name__}")
    try:
        return tomllib.loads(text), source, base
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{source}: not valid TOML: {exc}") from None


class Randomisation:
    """The spec of an environment's episodes and their draws."""

    def __init__(self, randomise, scenario: dict, name: str, observation: str | None = None):
        tables, source, base = _tables(randomise)
        if "scenario" in tables:
            raise SpecError(
                f"{source}: [scenario]: the environment is the scenario (it flies scenario.kind = "
                f"{scenario['kind']}); give the tables to randomise only"
            )
        camp = tables.get("campaign", {})
        if isinstance(camp, dict):  # (anything else the parser refuses, as it would in a campaign spec)
            camp = {"trials": DEFAULT_TRIALS, **({"name": name} if source == "<randomise>" else {}), **camp}
        sensors = tables.get("sensors", {})
        if observation is not None and isinstance(sensors, dict):
            if "estimator" in sensors:
                raise SpecError(
                    f"{source}: sensors.estimator and observation={observation!r} at once: give one of them"
                )
            tables["sensors"] = {**sensors, "estimator": "ekf" if observation == "ekf" else "groundtruth"}
        self.spec: CampaignSpec = spec_from_tables({**tables, "campaign": camp, "scenario": scenario}, source, base)
        # what a results folder's campaign.json holds, as JSON text: immutable, so every episode's info
        # carries it without a copy
        self.campaign_json = json.dumps(spec_to_json(self.spec), indent=1) + "\n"

    def draw(self, rng, trial: int | None = None) -> Episode:
        """Trial ``trial`` (None: drawn from ``rng``), skipping drawn trials that cannot fly."""
        skipped: list[str] = []
        for _ in range(REDRAWS):
            i = int(rng.integers(self.spec.trials)) if trial is None else int(trial)
            values = sample(self.spec, i)
            try:
                return Episode(i, values, setup(self.spec, values), tuple(skipped))
            except ValueError as exc:  # a drawn airframe that cannot lift itself
                if trial is not None:
                    raise ValueError(f"trial {i}: {exc}") from None
                skipped.append(f"trial {i}: {exc}")
        raise ValueError(f"{self.spec.source}: {REDRAWS} trials in a row cannot fly: {skipped[-1]}")


def write_replay(info: dict, out) -> Path:
    """Write the results folder that ``trisitl campaign replay OUT TRIAL`` flies an episode's draw
    from: its ``campaign.json``, from the ``info`` of the episode's ``reset``. Returns the folder."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    campaign = info["campaign"]
    (out / "campaign.json").write_text(campaign if isinstance(campaign, str) else json.dumps(campaign, indent=1) + "\n")
    return out
