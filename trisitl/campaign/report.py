"""``trisitl campaign report DIR``: the figures of a campaign and a short Markdown summary.

- ``outcome_vs_values.png``: the RMS position error (after 7 s) of every trial against each
  varied value, coloured by outcome;
- ``histograms.png``: outcomes, RMS error, maximum tilt, integrator peak, saturation time;
- ``envelope.png``: the band the flown trajectories filled around the reference, per axis and seen
  from above;
- ``gain_plane.png`` (when two gains vary): where flights stayed stable in the gain plane, with the
  region where the gains meet the paper's sufficient conditions (eq 22-26,
  :func:`autopilot.control.gain_check.check_gains`) shaded;
- ``summary.md`` embedding them.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from trisitl.campaign.results import load_results, load_track  # noqa: E402
from trisitl.campaign.spec import CampaignSpec, key_type  # noqa: E402

OUTCOME_COLORS = {
    "completed": "tab:green",
    "lost control": "tab:red",
    "failsafe": "tab:orange",
    "timeout": "tab:purple",
}
GAIN_PAIRS = (("gains.k_x", "gains.k_v"), ("gains.k_R", "gains.k_Omega"))
RMS = "rms_position_error_after_7s_m"


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _positions_of(values: list, kind: str):
    """x positions for a column: numbers as they are, strings as category indices (jittered)."""
    if kind != "str":
        return np.array(values, dtype=float), None
    cats = sorted(set(values))
    idx = np.array([cats.index(v) for v in values], dtype=float)
    return idx + np.linspace(-0.15, 0.15, len(idx)) if len(idx) > 1 else idx, cats


def outcome_vs_values(spec: CampaignSpec, rows: list[dict], path: Path) -> Path | None:
    keys = spec.varied
    if not keys:
        return None
    n = len(keys)
    cols = min(3, n)
    fig, axs = plt.subplots(math.ceil(n / cols), cols, figsize=(4.6 * cols, 3.6 * math.ceil(n / cols)), squeeze=False)
    rms = np.array([r[RMS] for r in rows])
    floor = np.nanmin(rms[rms > 0]) if np.any(rms > 0) else 1e-6
    for ax, key in zip(axs.flat, keys):
        x, cats = _positions_of([r[key] for r in rows], key_type(key))
        for outcome, color in OUTCOME_COLORS.items():
            sel = np.array([r["outcome"] == outcome for r in rows])
            if sel.any():
                y = np.where(np.isfinite(rms[sel]), np.maximum(rms[sel], floor), np.nan)
                ax.scatter(
                    x[sel],
                    y,
                    s=14,
                    color=color,
                    alpha=0.75,
                    label=f"{outcome} ({sel.sum()})",
                    marker="o" if outcome == "completed" else "x",
                )
        if cats is not None:
            ax.set_xticks(range(len(cats)), cats)
        ax.set(xlabel=key, ylabel="RMS position error after 7 s [m]", yscale="log")
        ax.grid(True, alpha=0.3, which="both")
        ax.legend(fontsize=7)
    for ax in list(axs.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle(f"{spec.name}: outcome and tracking error against each varied value")
    return _save(fig, path)


def histograms(spec: CampaignSpec, rows: list[dict], path: Path) -> Path:
    fig, axs = plt.subplots(1, 5, figsize=(22, 3.8))
    names = list(OUTCOME_COLORS)
    counts = [sum(r["outcome"] == o for r in rows) for o in names]
    axs[0].bar(range(len(names)), counts, color=[OUTCOME_COLORS[o] for o in names])
    axs[0].set_xticks(range(len(names)), names, rotation=15)
    axs[0].set(title=f"outcomes of {len(rows)} trials", ylabel="trials")
    done = [r for r in rows if r["outcome"] == "completed"]
    for ax, (key, label) in zip(
        axs[1:],
        (
            (RMS, "RMS position error after 7 s [m]"),
            ("max_tilt_deg", "maximum tilt [deg]"),
            ("integrator_peak_ms", "integrator peak ||chi|| [m s]"),
            ("saturation_time_s", "time at an actuator limit [s]"),
        ),
    ):
        v = np.array([r[key] for r in done], dtype=float)
        v = v[np.isfinite(v)]
        if len(v):
            ax.hist(v, bins=min(30, max(5, len(v) // 3)), color="tab:blue", alpha=0.8)
        ax.set(title=f"{label} (completed)", xlabel=label, ylabel="trials")
        ax.grid(True, alpha=0.3)
    fig.suptitle(spec.name)
    return _save(fig, path)


def envelope(spec: CampaignSpec, rows: list[dict], out: Path, path: Path) -> Path | None:
    tracks: list[tuple[dict, Any]] = [(r, load_track(out, r["trial"])) for r in rows]  # (a track or None, then a track)
    tracks = [(r, t) for r, t in tracks if t is not None and len(t["t"]) > 1]
    if not tracks:
        return None
    t_end = np.median([t["t"][-1] for _, t in tracks])
    grid = np.linspace(0.0, t_end, 400)
    fig = plt.figure(figsize=(16, 8))
    axes = [fig.add_subplot(2, 3, i + 1) for i in range(3)]
    top = fig.add_subplot(2, 3, (4, 6))
    ok = [t for r, t in tracks if r["outcome"] == "completed"] or [t for _, t in tracks]
    P = np.array([[np.interp(grid, t["t"], t["position"][:, i], right=np.nan) for i in range(3)] for t in ok])
    ref_track = ok[0]
    for i, (ax, name) in enumerate(zip(axes, ("north x", "east y", "down z"))):
        lo, hi = np.nanmin(P[:, i], axis=0), np.nanmax(P[:, i], axis=0)
        p5, p95 = np.nanpercentile(P[:, i], 5, axis=0), np.nanpercentile(P[:, i], 95, axis=0)
        ax.fill_between(grid, lo, hi, color="tab:blue", alpha=0.18, label=f"min-max of {len(ok)} completed")
        ax.fill_between(grid, p5, p95, color="tab:blue", alpha=0.35, label="5-95 %")
        if spec.scenario.kind.startswith("paper"):  # one reference for all trials
            ax.plot(ref_track["t"], ref_track["ref_position"][:, i], "k--", lw=1.0, label="reference")
        ax.set(title=f"{name}", xlabel="time [s]", ylabel="position, NED [m]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    for r, t in tracks:
        top.plot(
            t["position"][:, 1], t["position"][:, 0], lw=0.6, alpha=0.5, color=OUTCOME_COLORS.get(r["outcome"], "grey")
        )
    top.plot(ref_track["ref_position"][:, 1], ref_track["ref_position"][:, 0], "k--", lw=1.2, label="reference")
    lost = sum(r["outcome"] != "completed" for r, _ in tracks)
    top.set(
        title=f"seen from above: every flown path (green completed, red/orange/purple not: {lost})",
        xlabel="east y [m]",
        ylabel="north x [m]",
        aspect="equal",
    )
    if spec.scenario.kind.startswith("paper"):
        ref = ref_track["ref_position"]
        pad = 2.0 + np.ptp(ref[:, :2], axis=0).max() * 0.3
        top.set(
            xlim=(ref[:, 1].min() - pad, ref[:, 1].max() + pad), ylim=(ref[:, 0].min() - pad, ref[:, 0].max() + pad)
        )
    top.grid(True, alpha=0.3)
    top.legend(fontsize=8)
    fig.suptitle(f"{spec.name}: the flown trajectories around the reference")
    return _save(fig, path)


def _gain_pair(spec: CampaignSpec) -> tuple[str, str] | None:
    varied = set(spec.varied)
    for a, b in GAIN_PAIRS:
        if a in varied and b in varied:
            return a, b
    g = sorted(k for k in varied if k.startswith("gains."))
    return (g[0], g[1]) if len(g) >= 2 else None


def check_region(spec: CampaignSpec, pair: tuple[str, str], xs, ys, rows: list[dict]) -> np.ndarray:
    """check_gains over a grid of the pair (the other gains as the campaign's first trial had them)."""
    from autopilot.control.controller import Gains
    from autopilot.control.gain_check import check_gains
    from trisitl.campaign.trials import nominal_airframe

    base = {k: getattr(Gains(), k) for k in ("k_x", "k_v", "k_i", "k_R", "k_Omega")}
    base.update(
        {k.split(".", 1)[1]: rows[0][k] for k in spec.vary if k.startswith("gains.") and k.split(".", 1)[1] in base}
    )
    mass = rows[0].get("belief.mass", nominal_airframe(spec).mass)
    a, b = pair[0].split(".", 1)[1], pair[1].split(".", 1)[1]
    ok = np.zeros((len(ys), len(xs)), dtype=bool)
    for j, y in enumerate(ys):
        for i, x in enumerate(xs):
            g = {**base, a: float(x), b: float(y)}
            ok[j, i] = check_gains(g["k_x"], g["k_v"], g["k_i"], g["k_R"], g["k_Omega"], mass, refine=False).ok
    return ok


def gain_plane(spec: CampaignSpec, rows: list[dict], path: Path, resolution: int = 22) -> tuple[Path, dict] | None:
    pair = _gain_pair(spec)
    if pair is None:
        return None
    x = np.array([r[pair[0]] for r in rows], dtype=float)
    y = np.array([r[pair[1]] for r in rows], dtype=float)
    stable = np.array([r["outcome"] == "completed" for r in rows])

    def span(v) -> tuple[float, float]:
        lo, hi = v.min(), v.max()
        pad = 0.06 * (hi - lo or max(abs(hi), 1.0))
        return max(lo - pad, 1e-3), hi + pad

    xs, ys = np.linspace(*span(x), resolution), np.linspace(*span(y), resolution)
    ok = check_region(spec, pair, xs, ys, rows)
    fig, ax = plt.subplots(figsize=(8, 6.5))
    ax.contourf(xs, ys, ok.astype(float), levels=[0.5, 1.5], colors=["tab:blue"], alpha=0.18)
    if ok.any() and not ok.all():
        ax.contour(xs, ys, ok.astype(float), levels=[0.5], colors=["tab:blue"], linewidths=1.5)
    ax.scatter(x[stable], y[stable], s=36, color="tab:green", marker="o", label=f"flown, stable ({stable.sum()})")
    ax.scatter(x[~stable], y[~stable], s=40, color="tab:red", marker="x", label=f"flown, not ({(~stable).sum()})")
    ax.plot([], [], color="tab:blue", lw=6, alpha=0.3, label="meets eq 22-26 (trisitl check-gains)")
    from autopilot.control.controller import Gains

    d = Gains()
    px, py = getattr(d, pair[0].split(".")[1]), getattr(d, pair[1].split(".")[1])
    ax.plot([px], [py], marker="*", color="k", ms=14, ls="", label="Table 2")
    ax.set(xlabel=pair[0], ylabel=pair[1], title=f"{spec.name}: stable flights and the gain check's region")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    # how the flown boundary sits against the check's
    inside = np.array([check_region(spec, pair, [xi], [yi], rows)[0, 0] for xi, yi in zip(x, y)])
    stats = {
        "pair": list(pair),
        "flown": int(len(rows)),
        "stable": int(stable.sum()),
        "check_passes": int(inside.sum()),
        "stable_and_check_passes": int((stable & inside).sum()),
        "stable_but_check_fails": int((stable & ~inside).sum()),
        "unstable_but_check_passes": int((~stable & inside).sum()),
    }
    return _save(fig, path), stats


def write_report(out: Path, say=print) -> Path:
    out = Path(out)
    spec, rows = load_results(out)
    if not rows:
        raise ValueError(f"{out}: no trials yet")
    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    paths = {}
    paths["outcome"] = outcome_vs_values(spec, rows, figs / "outcome_vs_values.png")
    paths["hist"] = histograms(spec, rows, figs / "histograms.png")
    paths["envelope"] = envelope(spec, rows, out, figs / "envelope.png")
    gp = gain_plane(spec, rows, figs / "gain_plane.png")
    paths["gain"], gain_stats = gp if gp else (None, None)
    summary = {}
    if (out / "summary.json").exists():
        summary = json.loads((out / "summary.json").read_text())
    counts = {o: sum(r["outcome"] == o for r in rows) for o in OUTCOME_COLORS}
    done = [r for r in rows if r["outcome"] == "completed"]
    rms = np.array([r[RMS] for r in done])
    lines = [
        f"# Campaign {spec.name}",
        "",
        f"Scenario `{spec.scenario.kind}`"
        f"{' (' + spec.scenario.mission_name + ')' if spec.scenario.mission_name else ''}, "
        f"{spec.scenario.duration_s:g} s, spec seed {spec.seed}; {len(rows)} of {spec.trials} trials in this folder.",
        "",
        "| outcome | trials |",
        "|---|---|",
        *(f"| {o} | {n} |" for o, n in counts.items()),
        "",
    ]
    if len(rms):
        lines += [
            f"Completed flights: RMS position error after 7 s median {np.median(rms):.4g} m, "
            f"95th percentile {np.percentile(rms, 95):.4g} m, worst {rms.max():.4g} m; "
            f"maximum tilt up to {max(r['max_tilt_deg'] for r in done):.1f} deg.",
            "",
        ]
    lines += [
        "Varied: "
        + (", ".join(f"`{k}` ({spec.vary[k].kind} {list(spec.vary[k].values)[:6]})" for k in spec.varied) or "nothing")
        + ".",
        "",
    ]
    if summary.get("trials_per_minute"):
        lines += [
            f"Last run: {summary['flown_now']} trials on {summary['where']} in {summary['wall_s']} s "
            f"({summary['trials_per_minute']} trials/min); workers' peak RSS {summary['workers_peak_rss_mb']} MB.",
            "",
        ]
    if gain_stats:
        g = gain_stats
        lines += [
            f"Gain plane `{g['pair'][0]}` x `{g['pair'][1]}`: {g['stable']} of {g['flown']} flights stable; "
            f"the paper's sufficient conditions (eq 22-26) hold at {g['check_passes']}. Stable where the check "
            f"fails: {g['stable_but_check_fails']}; unstable where it passes: {g['unstable_but_check_passes']}.",
            "",
        ]
    bad = [r for r in rows if r["outcome"] != "completed"][:8]
    if bad:
        lines += [
            "Some trials that did not complete (`trisitl campaign replay DIR TRIAL --out DIR2` flies one again):",
            "",
            *(f"- trial {r['trial']}: {r['outcome']} ({r['outcome_detail']})" for r in bad),
            "",
        ]
    for key, title in (
        ("outcome", "Outcome and error against each varied value"),
        ("hist", "Histograms"),
        ("envelope", "Envelope of the flown trajectories"),
        ("gain", "Gain plane"),
    ):
        if paths[key] is not None:
            lines += [f"## {title}", "", f"![{title}](figures/{paths[key].name})", ""]  # type: ignore[union-attr]  # (not None: checked)
    md = out / "summary.md"
    md.write_text("\n".join(lines))
    for p in paths.values():
        if p is not None:
            say(f"wrote {p}")
    say(f"wrote {md}")
    return md
