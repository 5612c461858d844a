"""Figures and a report (HTML with embedded images, and Markdown) from a compare folder.

Reads only files: ``settings.json``, ``summary.parquet`` and the per-run logs.
"""

from __future__ import annotations

import base64
import contextlib
import contextvars
import html
import json
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import InputError
from .fileio import atomic_output, atomic_write_text

#: the paper's simulation figures (docs/conventions.md, "The paper's numbers"), shown where our setting matches
PAPER = {
    ("drl", "mean_error"): 0.068, ("nmpc", "mean_error"): 0.146,
    ("drl", "e_ave"): 1.917, ("nmpc", "e_ave"): 2.018,
    ("drl", "compute_median_s"): 100e-6, ("nmpc", "compute_median_s"): 1e-3,
}
COLUMNS = [("mean_error", "mean error [m]", 1.0, "{:.4f}"), ("rmse", "RMSE [m]", 1.0, "{:.4f}"),
           ("heading_rmse", "heading RMSE [rad]", 1.0, "{:.4f}"), ("mean_thrust", "mean thrust [N]", 1.0, "{:.3f}"),
           ("e_ave", "E_ave [√N]", 1.0, "{:.3f}"), ("thrust_rate", "thrust rate [N/step]", 1.0, "{:.3f}"),
           ("power", "power proxy [N^1.5]", 1.0, "{:.2f}"), ("chatter", "runs with thrust chatter [%]", 100.0, "{:.0f}"),
           ("compute_median_s", "compute median [ms]", 1e3, "{:.3f}"), ("compute_p99_s", "compute p99 [ms]", 1e3, "{:.3f}"),
           ("max_error", "max error, mean over repeats [m]", 1.0, "{:.3f}"), ("frac_beyond_half_m", "time beyond 0.5 m [%]", 100.0, "{:.1f}"),
           ("left_corridor", "runs leaving the 1 m corridor [%]", 100.0, "{:.0f}")]


from .folders import COMPARE_SCHEMA, DIFFERENCES, REPORT_HTML, REPORT_MD, SUMMARY_CSV, compare_folders, is_run_folder, load_compare, run_rows  # noqa: E402,F401


def _group_colors(settings) -> tuple[dict[str, str], dict[str, str]]:
    """A colour per controller, shared by the members of a group (the seeds of one policy), and the groups."""
    groups = settings.get("groups") or {c: c for c in settings["controllers"]}
    order = list(dict.fromkeys(groups.get(c, c) for c in settings["controllers"]))
    gcolor = {g: f"C{i % 10}" for i, g in enumerate(order)}
    return {**gcolor, **{c: gcolor[groups.get(c, c)] for c in settings["controllers"]}}, groups


#: what each figure shows (the report's captions)
CAPTIONS = {
    "repeats": "Per repeat (T1, T2, ...; at most three shown) (each its own wind, wave, current and noise draw, the same for every controller): "
               "the paths with the reference (top; the inset zooms on a 0.4 m window at mid-run), and the "
               "position error |p - p_d| over time (bottom). Several seeds of one policy share a colour.",
    "states": "Heading and body velocities against their references (repeat 0; one controller per group).",
    "thrust": "The four thrusts per controller (repeat 0), on shared axes; dashed: the +-f_max limits.",
    "disturbances": "The disturbances the logs hold (repeat 0, as the first controller met them): wind + wave force "
                    "and moment in the body frame, and the current in the body frame.",
    "compute": "Controller compute time per step on this machine, all repeats (log scale); the estimator's time "
               "is not included.",
    "learning": "Training: the return of every episode and its running mean (top), the held-out mean error at "
                "each evaluation (bottom, log scale).",
    "learning_curves": "Held-out mean error over training per group: each seed (thin), the mean over seeds (bold), "
                       "the min-max band across seeds.",
    "metrics": "Mean error and mean thrust per controller with their 95 % Student t intervals (n = the repeats; "
               "hatched: several training seeds pooled, n = the seeds, over the seeds' means).",
    "pareto": "Tracking against effort: every repeat as a dot, each controller's mean with its 95 % Student t "
              "interval on both axes (n = the repeats; a group of seeds: n = the seeds; none with one repeat); the line joins the Pareto front (no other controller is better on both). "
              "Down and left is better.",
}


def _representatives(settings) -> list[str]:
    """One controller per group (the first seed of a pooled policy), in order."""
    _, groups = _group_colors(settings)
    seen, out = set(), []
    for c in settings["controllers"]:
        g = groups.get(c, c)
        if g not in seen:
            seen.add(g)
            out.append(c)
    return out


def _repeats_figure(settings, logs, out: Path) -> Path:
    """The paper's T1-T3 figure: per repeat, the paths with the reference (top) and the position error (bottom)."""
    ctrls, n = settings["controllers"], settings["repeats"]
    colors, groups = _group_colors(settings)
    cols = min(n, 3)
    fig, axes = _subplots(2, cols, figsize=(4.6 * cols, 6.5), squeeze=False, gridspec_kw={"height_ratios": [1, 1.3]})
    for r in range(cols):
        top, bottom = axes[0, r], axes[1, r]
        ref = logs[(ctrls[0], r)].data
        mid = len(ref) // 2
        cx, cy = float(ref.x_ref.iloc[mid]), float(ref.y_ref.iloc[mid])
        inset = top.inset_axes([0.62, 0.05, 0.36, 0.5])
        for ax in (top, inset):
            ax.plot(ref.x_ref, ref.y_ref, "k--", lw=1.4, label="reference")
        shown = set()
        for c in ctrls:
            d = logs[(c, r)].data
            g = groups.get(c, c)
            label = None if g in shown else g
            shown.add(g)
            lw = 0.8 if g != c else 1.2
            top.plot(d.x, d.y, color=colors[c], lw=lw, label=label)
            inset.plot(d.x, d.y, color=colors[c], lw=lw)
            bottom.plot(d.t, np.hypot(d.x - d.x_ref, d.y - d.y_ref), color=colors[c], lw=lw, label=label)
        inset.set(xlim=(cx - 0.2, cx + 0.2), ylim=(cy + 0.2, cy - 0.2), xticks=[], yticks=[])
        top.indicate_inset_zoom(inset, edgecolor="0.4")
        top.set(xlabel="x [m]", ylabel="y [m] (to starboard)", title=f"T{r + 1}: repeat {r}", aspect="equal")
        top.invert_yaxis()
        bottom.set(xlabel="t [s]", ylabel="position error [m]", title=f"T{r + 1}: position error")
    axes[1, 0].legend(fontsize=7, loc="upper right")
    return _save(fig, out / "repeats.png")


def _states_figure(settings, logs, out: Path) -> Path:
    """Heading and body velocities against their references, one controller per group (repeat 0)."""
    colors, _ = _group_colors(settings)
    reps = _representatives(settings)
    fig, axes = _subplots(4, 1, figsize=(8, 8.5), sharex=True)
    ref = logs[(reps[0], 0)].data
    for ax, (key, label) in zip(axes, (("psi", "heading psi [rad]"), ("u", "surge u [m/s]"), ("v", "sway v [m/s]"),
                                       ("r", "yaw rate r [rad/s]"))):
        ax.plot(ref.t, ref[f"{key}_ref"], "k--", lw=1.2, label="reference")
        for c in reps:
            d = logs[(c, 0)].data
            ax.plot(d.t, np.unwrap(d[key]) if key == "psi" else d[key], color=colors[c], lw=0.9, label=c)
        ax.set(ylabel=label)
    axes[0].legend(fontsize=7, ncol=3)
    axes[-1].set_xlabel("t [s]")
    return _save(fig, out / "states.png")


def _thrust_figure(settings, logs, out: Path) -> Path:
    reps = _representatives(settings)
    f_max = float((settings.get("plant") or {}).get("f_max", 6.0))
    fig, axes = _subplots(len(reps), 1, figsize=(8, 2.3 * len(reps) + 0.6), sharex=True, sharey=True, squeeze=False)
    for ax, c in zip(axes[:, 0], reps):
        d = logs[(c, 0)].data
        for i, f in enumerate(("f1", "f2", "f3", "f4")):
            ax.plot(d.t, d[f], lw=0.8, label=["f1 left", "f2 right", "f3 bow", "f4 stern"][i])
        for y in (-f_max, f_max):
            ax.axhline(y, color="0.3", ls="--", lw=0.8)
        ax.set(ylabel="thrust [N]", title=f"{c}: thrusts (repeat 0)", ylim=(-1.1 * f_max, 1.1 * f_max))
    axes[0, 0].legend(ncol=4, fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    return _save(fig, out / "thrust.png")


def _disturbance_figure(settings, logs, out: Path) -> Path:
    d = logs[(settings["controllers"][0], 0)].data
    fig, axes = _subplots(3, 1, figsize=(8, 6.5), sharex=True)
    axes[0].plot(d.t, d.tau_env_x, lw=0.9, label="X (surge)")
    axes[0].plot(d.t, d.tau_env_y, lw=0.9, label="Y (sway)")
    axes[0].set(ylabel="force [N]", title="wind + waves, body frame")
    axes[1].plot(d.t, d.tau_env_n, lw=0.9, color="C2")
    axes[1].set(ylabel="moment N [N m]")
    axes[2].plot(d.t, d.current_u, lw=0.9, label="u_c")
    axes[2].plot(d.t, d.current_v, lw=0.9, label="v_c")
    axes[2].set(ylabel="current [m/s]", xlabel="t [s]", title="current, body frame")
    axes[0].legend(fontsize=8)
    axes[2].legend(fontsize=8)
    return _save(fig, out / "disturbances.png")


def _time_hist(ax, t_ms: np.ndarray, label: str, **style) -> None:
    """One controller's times per step [ms] as a step histogram on log bins, its median and p99 in the label."""
    ax.hist(t_ms, bins=np.geomspace(max(t_ms.min(), 1e-3), t_ms.max() * 1.01, 60), histtype="step",
            label=f"{label}: median {np.median(t_ms):.3f} ms, p99 {np.percentile(t_ms, 99):.3f} ms", **style)


def _compute_figure(settings, logs, out: Path) -> Path:
    colors, _ = _group_colors(settings)
    reps = _representatives(settings)
    fig, ax = _subplots(figsize=(8, 3.8))
    for c in reps:
        data = [logs[(c, r)].data for r in range(settings["repeats"])]
        t = np.concatenate([d.compute_time_s.to_numpy() for d in data]) * 1e3
        t = t[t > 0]
        if len(t):
            _time_hist(ax, t, c, lw=1.4, color=colors[c])
        # the measurement-to-thrust part of it, for a controller that prepares between steps (the NMPC's rti)
        if len(t) and all("feedback_time_s" in d for d in data):
            fb = np.concatenate([d.feedback_time_s.to_numpy() for d in data]) * 1e3
            fb = fb[fb > 0]
            if len(fb) and np.median(fb) < 0.9 * np.median(t):
                _time_hist(ax, fb, f"{c}, feedback only", lw=1.0, ls="--", color=colors[c])
    ax.set(xscale="log", xlabel="compute time per step [ms] (dashed: measurement to thrust)", ylabel="steps",
           title="controller compute time")
    ax.legend(fontsize=8)
    return _save(fig, out / "compute.png")


def _figures(settings, summary, logs, out: Path) -> dict[str, Path]:
    colors, _ = _group_colors(settings)
    return {"repeats": _repeats_figure(settings, logs, out), "states": _states_figure(settings, logs, out),
            "thrust": _thrust_figure(settings, logs, out), "disturbances": _disturbance_figure(settings, logs, out),
            "compute": _compute_figure(settings, logs, out),
            "metrics": _interval_bars(summary, out / "metrics.png", colors),
            "pareto": _pareto_figure(settings, summary, out / "pareto.png", colors)}


def per_run_rows(summary) -> pd.DataFrame:
    """The summary's one-row-per-run part (its aggregate and pooled rows dropped), repeats as integers."""
    runs = summary[~summary["repeat"].astype(str).isin(("aggregate", "pooled"))].copy()
    runs["repeat"] = runs["repeat"].astype(int)
    if "group" not in runs:
        runs["group"] = runs["controller"]
    return runs


def _pareto_figure(settings, summary, path: Path, colors: dict[str, str]) -> Path:
    """Mean error vs mean thrust: each repeat a dot, each controller's (group's) mean with t intervals, the front."""
    from .metrics import PARETO_AXES, group_samples, verdict
    from .stats import pooled_interval

    runs = per_run_rows(summary)
    xkey, ykey = PARETO_AXES[1], PARETO_AXES[0]
    fig, ax = _subplots(figsize=(7, 5))
    if xkey not in runs:  # a folder from before the thrust metrics
        ax.text(0.5, 0.5, "no mean thrust in this folder's summary: rerun compare", ha="center", transform=ax.transAxes)
        return _save(fig, path)
    groups = list(dict.fromkeys(runs.group))
    means = {}
    for g in groups:
        member = runs[runs.group == g]
        color = colors.get(g, colors.get(member.controller.iloc[0], "C0"))
        ax.scatter(member[xkey], member[ykey], s=12, alpha=0.35, color=color)
        cx, cy = (pooled_interval(group_samples(runs, g, k)) for k in (xkey, ykey))
        ex = None if cx.low != cx.low else [[cx.mean - cx.low], [cx.high - cx.mean]]
        ey = None if cy.low != cy.low else [[cy.mean - cy.low], [cy.high - cy.mean]]
        ax.errorbar([cx.mean], [cy.mean], xerr=ex, yerr=ey, fmt="o", ms=7, capsize=4, color=color, label=g)
        means[g] = (cx.mean, cy.mean)
    v = verdict(runs, settings.get("criterion", "mean_error"))
    if v is not None and len(v.pareto) > 1:
        front = sorted(means[g] for g in v.pareto)
        ax.plot([p[0] for p in front], [p[1] for p in front], "k--", lw=1, label="Pareto front")
    ax.set(xlabel="mean thrust sum_i |f_i| [N]", ylabel="mean error [m]",
           title="error vs effort: repeats (dots), means with 95 % t intervals")
    ax.legend(fontsize=8)
    return _save(fig, path)


def _interval_bars(summary, path: Path, colors: dict[str, str] | None = None, title: str = "") -> Path:
    """Mean error and E_ave per controller (and pooled group) with their 95 % intervals as error bars."""
    rows = summary[summary["repeat"].astype(str).isin(("aggregate", "pooled"))]
    names = [str(c) for c in rows.controller]
    fig, axes = _subplots(1, 2, figsize=(max(9, 0.7 * len(names) + 4), 4.2))
    second = ("mean_thrust", "mean thrust", "[N]") if "mean_thrust" in rows else ("e_ave", "E_ave", "[√N]")
    for ax, (key, label, unit) in zip(axes, (("mean_error", "mean error", "[m]"), second)):
        mean = rows[key].to_numpy(dtype=float)
        if f"{key}_ci_low" in rows:
            low = np.nan_to_num(mean - rows[f"{key}_ci_low"].to_numpy(dtype=float))
            high = np.nan_to_num(rows[f"{key}_ci_high"].to_numpy(dtype=float) - mean)
            err = np.vstack([low, high])
        else:
            err = None
        hatch = ["//" if r == "pooled" else "" for r in rows["repeat"].astype(str)]
        bars = ax.bar(range(len(names)), mean, yerr=err, capsize=4,
                      color=[(colors or {}).get(n, f"C{i % 10}") for i, n in enumerate(names)])
        for b, h in zip(bars, hatch):
            b.set_hatch(h)
        tilt = len(names) > 4 or sum(len(n) for n in names) > 40
        ax.set_xticks(range(len(names)), names, rotation=30 if tilt else 0, ha="right" if tilt else "center",
                      fontsize=8)
        ax.set(ylabel=f"{label} {unit}", title=f"{label}: mean, 95 % t interval{title}")
    return _save(fig, path)


def _subplots(nrows: int = 1, ncols: int = 1, *, figsize, **kwargs):
    """A figure and its axes without pyplot: no global backend or figure registry is touched."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, **kwargs)


def _own(path: Path) -> Path:
    """An output of the report in its folder: refused when it is a symlink (it could point at a log or out of
    the folder: writing through it would destroy what it points at)."""
    if path.is_symlink():
        raise InputError(f"{path} is a symlink; the report writes its own files there: remove the link and run "
                         "report again")
    return path


#: whether this report also writes each figure as SVG (``report --svg``): a third of a report's time
_SVG = contextvars.ContextVar("asvctl_report_svg", default=False)


@contextlib.contextmanager
def _svg(on: bool):
    token = _SVG.set(bool(on))
    try:
        yield
    finally:
        _SVG.reset(token)


def _save(fig, path: Path) -> Path:
    """The figure as PNG (embedded in the HTML), and as SVG beside it with ``--svg``. Without it, an SVG an
    earlier ``report --svg`` left is removed: it would show an older figure beside the new PNG."""
    svg = _own(path.with_suffix(".svg"))
    _own(path)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    if _SVG.get():
        with atomic_output(svg) as tmp:
            fig.savefig(tmp, format="svg")
    else:
        svg.unlink(missing_ok=True)
    return path


def _interval_notes(folder: Path, summary) -> list[str]:
    """The 95 % intervals of the summary and differences.csv, with their n and method, as report notes."""
    agg = summary[summary["repeat"] == "aggregate"]
    if "mean_error_ci_low" not in agg or agg["mean_error_ci_low"].isna().all():
        return []
    method = agg["ci_method"].iloc[0] if "ci_method" in agg else "bootstrap (percentile; an older folder)"
    n = f", n = {int(agg['ci_n'].iloc[0])} repeats" if "ci_n" in agg else ""
    parts = [f"{r.controller} {r.mean_error:.4f} [{r.mean_error_ci_low:.4f}, {r.mean_error_ci_high:.4f}] m"
             for r in agg.itertuples()]
    notes = [f"Mean error with its 95 % {method} interval over the repeats{n} (asvctl.stats): "
             + "; ".join(parts) + "."]
    dpath = folder / DIFFERENCES
    if dpath.is_file():
        d = pd.read_csv(dpath)
        for r in d[d.metric == "mean_error"].itertuples():
            verdict = "excludes zero" if r.excludes_zero else "includes zero: no difference shown at 95 %"
            basis = f"; {r.ci_method}, n = {int(r.ci_n)}" if hasattr(r, "ci_n") else ""
            notes.append(f"{r.controller} minus {r.minus}, mean error: {r.mean_difference:+.4f} "
                         f"[{r.ci_low:+.4f}, {r.ci_high:+.4f}] m, paired by repeat ({verdict}{basis}).")
    return notes


def _verdict_note(settings, summary) -> list[str]:
    from .metrics import verdict

    v = verdict(per_run_rows(summary), settings.get("criterion", "mean_error"))
    return [] if v is None else [line.strip() + "." for line in v.lines()]


def _paper_matches(settings) -> bool:
    """The paper's rows belong beside the paper's setting only: its sinusoid, its disturbances, the Roboat as both
    plant and model (no vessel file), and a run no longer than the paper's."""
    from .model import VesselParams
    from .trajectories import make_trajectory

    default = VesselParams().to_dict()
    return (settings["trajectory_name"] == "sinusoid"
            and settings["trajectory"] == make_trajectory("sinusoid").to_dict()
            and settings["scenario"].get("name") == "paper"
            and not settings.get("plant_file") and not settings.get("vessel_file")
            and settings.get("duration") is None and "seed_purpose" in settings  # the paper's 60 s, a known length
            and settings.get("plant", default) == default and settings.get("vessel", default) == default)


def _tables(settings, summary):
    """Rows of the metrics table: (controller, [cells]) plus the paper's row where it applies."""
    agg = summary[summary["repeat"] == "aggregate"].set_index("controller")
    rows = []
    for c in settings["controllers"]:
        rows.append((c, [fmt.format(agg.loc[c, key] * scale) if key in agg.columns else "–"
                         for key, _, scale, fmt in COLUMNS]))
    paper_rows = []
    if _paper_matches(settings):
        for c in settings["controllers"]:
            if any((c, key) in PAPER for key, *_ in COLUMNS):
                paper_rows.append((f"paper: {c}", [fmt.format(PAPER[(c, key)] * scale) if (c, key) in PAPER else "–"
                                                  for key, _, scale, fmt in COLUMNS]))
    return rows, paper_rows


def _policy_note(settings: dict) -> str:
    """The policy file(s) of a compare's controllers: one file, each controller's, or none."""
    if settings.get("policy"):
        return str(settings["policy"])
    paths = settings.get("policies") or {}
    if not paths:
        return "none (no controller with a policy)"
    if len(set(paths.values())) == 1:
        return f"{next(iter(paths.values()))} ({', '.join(paths)})"
    return "; ".join(f"{label}: {path}" for label, path in paths.items())


def report(folder: str | Path, svg: bool = False) -> dict[str, Path]:
    """Write PNG figures, ``report.md`` and a self-contained ``report.html`` into ``folder``.

    ``svg``: each figure also as SVG beside its PNG (``report --svg``)."""
    with _svg(svg):
        return _report(folder)


def _report(folder: str | Path) -> dict[str, Path]:
    folder = Path(folder)
    settings, summary, logs = load_compare(folder)
    figs = _figures(settings, summary, logs, folder)
    rows, paper_rows = _tables(settings, summary)
    heads = ["controller"] + [label for _, label, _, _ in COLUMNS]
    traj = settings["trajectory_name"]
    sc = settings["scenario"].get("name")
    title = f"asvctl report: {', '.join(settings['controllers'])} on {traj} ({sc}, {settings['repeats']} repeat{'s' * (settings['repeats'] != 1)})"
    vessel_note = settings.get("vessel_file") or "Roboat defaults"
    plant_note = settings.get("plant_file") or vessel_note
    policy_note = _policy_note(settings)
    notes = [f"Plant (simulated vessel): {plant_note}. Model given to the controllers: {vessel_note}. Policy: {policy_note}. Base seed {settings['seed']}; every controller of a "
             "repeat faced the same wind, wave, current and noise draws.",
             "Mean error = mean of |p - p_d| over the run; mean thrust = mean_t sum_i |f_i| [N]; E_ave = "
             "sqrt(mean thrust), the paper's energy figure, whose unit is sqrt(N) (the paper writes 'N'); thrust "
             "rate = mean sum_i |f_i(k) - f_i(k-1)| per step; power proxy = mean sum_i |f_i|^1.5 (momentum "
             "theory); chatter = the thrusts' RMS above 0.2 Hz over a quarter of f_max (docs/metrics.md); "
             "compute = controller wall time per step on this machine.",
             f"State estimator: {settings.get('estimator', 'none')} (the same for every controller"
             + ("; a hybrid blend gives its policy part what that policy was trained on, docs/hybrid.md)."
                if any(str(c).startswith("hybrid") for c in settings.get("controllers") or []) else ").")]
    if settings.get("interrupted"):
        why = f" It stopped because {settings['failed']}." if settings.get("failed") else ""
        notes.append(f"INTERRUPTED: {settings['repeats']} of the {settings.get('repeats_asked', '?')} repeats asked "
                     f"for finished; the figures are over those.{why}")
    if settings.get("seed_purpose") == "selection":
        notes.append(f"SELECTION SEEDS: base seed {settings['seed']} is in the selection range (from 1000000: the "
                     "sweep's evaluation and tune choose on these repeats). Numbers chosen on them are not results: "
                     "report with a base seed below 1000000.")
    notes += _interval_notes(folder, summary)
    notes += _verdict_note(settings, summary)
    if paper_rows:
        notes.append("Rows marked 'paper:' are the published simulation figures (Wang et al.: sinusoid with wind, "
                     "waves and current, the Roboat as plant and model; compute times measured on the vessel's "
                     "computer), shown because plant, model, scenario and trajectory are the paper's; see "
                     "docs/results.md for how the settings differ in detail.")
    else:
        notes.append("The paper reports simulation figures only for its sinusoid under its disturbances with the "
                     "Roboat as plant and model, so none are shown beside this setting.")
    return _write_pages(folder, title, notes, heads, [[name, *cells] for name, cells in rows + paper_rows], figs)


def _learning_curves(runs: list[dict], path: Path) -> Path:
    """Held-out mean error over training per group: each seed thin, the mean over seeds bold, min-max band."""
    fig, ax = _subplots(figsize=(8, 4.5))
    groups = list(dict.fromkeys(r["group"] for r in runs))
    for i, g in enumerate(groups):
        curves = [r["curve"] for r in runs if r["group"] == g]
        for c in curves:
            ax.plot(c.episode, c.eval_mean_error, color=f"C{i}", lw=0.6, alpha=0.5, marker=".", ms=3)
        episodes = sorted(set.intersection(*(set(c.episode) for c in curves)))
        if episodes:
            table = np.array([c.set_index("episode").loc[episodes, "eval_mean_error"].to_numpy() for c in curves])
            ax.fill_between(episodes, table.min(axis=0), table.max(axis=0), color=f"C{i}", alpha=0.15)
            ax.plot(episodes, table.mean(axis=0), color=f"C{i}", lw=2, marker="o", ms=4,  # one evaluation: a dot
                    label=f"{g or 'all'} ({len(curves)} seeds)")
    ax.set(xlabel="training episode", ylabel="held-out mean error [m]", yscale="log",
           title="learning curves: each seed (thin), mean over seeds (bold), min-max band")
    ax.legend(fontsize=8)
    return _save(fig, path)


def report_sweep(folder: str | Path, svg: bool = False) -> dict[str, Path]:
    """A sweep's own report: learning curves across seeds and interval bars per evaluation (``SWEEP/report.html``).

    ``svg``: each figure also as SVG beside its PNG."""
    with _svg(svg):
        return _report_sweep(folder)


def _report_sweep(folder: str | Path) -> dict[str, Path]:
    from .folders import CURVE, RUN_MARKER, finished_policies, read_sweep

    folder = Path(folder)
    record = read_sweep(folder)
    runs = []
    for run_id, policy, group in finished_policies(folder):
        curve_file = policy.parent / CURVE
        if curve_file.is_file():
            curve = pd.read_parquet(curve_file)
            runs.append({"run_id": run_id, "group": group,
                         "curve": curve[curve.eval_mean_error.notna()][["episode", "eval_mean_error"]]})
    if not runs:
        raise InputError(f"{folder}: no finished run to report; rerun the sweep to the end first")
    figs = {"learning_curves": _learning_curves(runs, folder / "learning_curves.png")}
    captions: dict[str, str] = {}
    summary_file = folder / SUMMARY_CSV
    notes = [f"{len(runs)} of {len(record['runs'])} runs finished ({RUN_MARKER} in each run folder).",
             "Intervals: 95 % Student t (asvctl.stats); a pooled row's interval is over its training seeds' means "
             "(n = the seeds; each seed's mean over the repeats), a single controller's over the repeats (n = the "
             "repeats); two pooled groups differ by Welch's interval."]
    md_rows = []
    if summary_file.is_file() and summary_file.stat().st_size > 1:
        summary = pd.read_csv(summary_file)
        for ev, table in summary.groupby("evaluation", sort=False):
            pooled_groups = set(table.group[table.repeat == "pooled"])  # their seeds are in the pooled row
            shown = table[(table.repeat == "pooled") | ~table.group.isin(pooled_groups)]
            figs[f"bars_{ev}"] = _interval_bars(shown, folder / f"bars_{ev}.png", title=f" ({ev})")
            captions[f"bars_{ev}"] = (f"Evaluation {ev}: mean error and effort per group with 95 % Student t intervals "
                                      "(hatched: a group of training seeds, its interval over the seeds' means, "
                                      "n = seeds; a baseline's over the repeats).")
            for r in shown.itertuples():
                md_rows.append([ev, str(r.controller), str(int(r.members)), f"{r.mean_error:.4f}",
                                f"[{r.mean_error_ci_low:.4f}, {r.mean_error_ci_high:.4f}]", f"{r.e_ave:.3f}",
                                f"[{r.e_ave_ci_low:.3f}, {r.e_ave_ci_high:.3f}]"])
    diff_file = folder / DIFFERENCES
    if diff_file.is_file() and diff_file.stat().st_size > 1:
        d = pd.read_csv(diff_file)
        for r in d.itertuples():
            unit = "m" if r.metric == "mean_error" else "N"
            notes.append(f"{r.evaluation}: {r.controller} minus {r.minus}, {r.metric}: {r.mean_difference:+.4f} "
                         f"[{r.ci_low:+.4f}, {r.ci_high:+.4f}] {unit} "
                         f"({'excludes zero' if r.excludes_zero else 'includes zero'}).")
    heads = ["evaluation", "group", "seeds", "mean error [m]", "95 % CI [m]", "E_ave [√N]", "95 % CI [√N]"]
    title = f"asvctl sweep report: {folder.name} ({len(runs)} runs)"
    if record.get("ray_address"):
        notes.append(f"Ray: {record['ray_address']}.")
    links = []  # each evaluation's own compare report, written now if it is missing
    from .folders import EVAL_DIR, RUNS_CSV, SUMMARY

    for ev_dir in sorted(p for p in (folder / EVAL_DIR).glob("*") if (p / SUMMARY).is_file()):
        if not (ev_dir / REPORT_HTML).is_file():
            _report(ev_dir)
        links.append((f"evaluation {ev_dir.name}: its compare report (verdict, Pareto front, every figure)",
                      f"{EVAL_DIR}/{ev_dir.name}/{REPORT_HTML}"))
    tables = []
    if (folder / RUNS_CSV).is_file():
        table = pd.read_csv(folder / RUNS_CSV)
        failed = table[table.state == "failed"] if "state" in table else table.iloc[0:0]
        rows = [[str(r.run_id), str(getattr(r, "error", "") or "")] for r in failed.itertuples()]
        tables.append(("Failed runs (rerun the same command to retry them)", ["run", "error"],
                       rows or [["none", "every run finished"]]))
    return _write_pages(folder, title, notes, heads, md_rows, figs, captions=captions, links=links, tables=tables)


def _write_pages(folder: Path, title: str, notes: list[str], heads: list[str], rows: list[list[str]],
                 figs: dict[str, Path], captions: dict[str, str] | None = None, links: list | None = None,
                 tables: list | None = None) -> dict[str, Path]:
    """``report.md`` and a self-contained ``report.html`` (images embedded, captions from :data:`CAPTIONS` and
    ``captions``; ``links``: (text, relative path); ``tables``: (title, heads, rows) after the main one)."""
    md_path, html_path = _own(folder / REPORT_MD), _own(folder / REPORT_HTML)
    caption = {**CAPTIONS, **(captions or {})}
    md = [f"# {title}", ""] + [f"- {n}" for n in notes] + [f"- [{t}]({href})" for t, href in links or []]
    md += ["", "| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    md += ["| " + " | ".join(row) + " |" for row in rows]
    for t, h, r in tables or []:
        md += ["", f"**{t}**", "", "| " + " | ".join(h) + " |", "|" + "---|" * len(h)]
        md += ["| " + " | ".join(x.replace("|", "/") for x in row) + " |" for row in r]
    md += [""] + [f"![{k}]({p.name})\n\n*{caption.get(k, k)}*"
                  + (f" ([SVG]({p.with_suffix('.svg').name}))" if _SVG.get() else "") + "\n"
                  for k, p in figs.items()] + [""]
    atomic_write_text(md_path, "\n".join(md))
    imgs = "\n".join(f'<figure><img alt="{k}" src="data:image/png;base64,{base64.b64encode(p.read_bytes()).decode()}">'
                     f"<figcaption>{html.escape(caption.get(k, k))}</figcaption></figure>" for k, p in figs.items())
    trs = "\n".join("<tr>" + "".join(f"<td>{html.escape(x)}</td>" for x in row) + "</tr>" for row in rows)
    link_items = "".join(f'<li><a href="{html.escape(href)}">{html.escape(t)}</a></li>' for t, href in links or [])
    for t, h, r in tables or []:
        trs += ("</table>\n<h3>" + html.escape(t) + "</h3>\n<table><tr>" + "".join(f"<th>{html.escape(x)}</th>" for x in h)
                + "</tr>" + "".join("<tr>" + "".join(f"<td>{html.escape(x)}</td>" for x in row) + "</tr>" for row in r))
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;max-width:980px;margin:2em auto;color:#222}}
table{{border-collapse:collapse}}td,th{{border:1px solid #bbb;padding:4px 8px;text-align:right}}
td:first-child{{text-align:left}}img{{max-width:100%}}figure{{margin:1.5em 0}}</style></head>
<body><h1>{html.escape(title)}</h1>
<ul>{''.join(f'<li>{html.escape(n)}</li>' for n in notes)}{link_items}</ul>
<table><tr>{''.join(f'<th>{html.escape(h)}</th>' for h in heads)}</tr>
{trs}</table>
{imgs}
<script>window.addEventListener("load", function () {{
  var ok = Array.prototype.every.call(document.images, function (i) {{ return i.complete && i.naturalWidth > 0; }});
  document.body.setAttribute("data-images-loaded", ok ? "true" : "false");
  document.body.setAttribute("data-image-count", String(document.images.length));
}});</script>
</body></html>
"""
    atomic_write_text(html_path, page)
    return {"html": html_path, "md": md_path, **figs}


def report_run(folder: str | Path, svg: bool = False) -> dict[str, Path]:
    """A training run's report: the learning curve (return and held-out error) and its config.

    ``svg``: each figure also as SVG beside its PNG."""
    with _svg(svg):
        return _report_run(folder)


def _report_run(folder: str | Path) -> dict[str, Path]:
    folder = Path(folder)
    try:
        from .folders import CURVE, read_run_config

        config = read_run_config(folder)
        curve = pd.read_parquet(folder / CURVE)
    except Exception as exc:  # json and pyarrow raise several types for damaged files
        raise InputError(f"{folder}: the run's config.json or learning_curve.parquet is damaged "
                         f"({type(exc).__name__}); rerun the training") from None
    fig, (ax1, ax2) = _subplots(2, 1, figsize=(8, 6), sharex=True)
    ax1.plot(curve.episode, curve["return"], lw=0.5, alpha=0.4, color="C0", label="episode return")
    w = max(1, min(20, len(curve)))
    ax1.plot(curve.episode.iloc[w - 1:], np.convolve(curve["return"], np.ones(w) / w, mode="valid"), color="C0",
             label=f"mean of {w}")
    ax1.set(ylabel="return")
    ax1.legend(fontsize=8)
    ev = curve[curve.eval_mean_error.notna()]
    ax2.plot(ev.episode, ev.eval_mean_error, "o-", color="C1")
    ax2.set(xlabel="episode", ylabel="held-out mean error [m]", yscale="log")
    figs = {"learning": _save(fig, folder / "learning.png")}
    notes = [f"{len(curve)} episodes, {int(curve.steps.iloc[-1]) if len(curve) else 0} steps; best held-out mean "
             f"error {ev.eval_mean_error.min():.4f} m" if len(ev) else "no evaluation yet",
             "Held-out evaluation: the default sinusoid and two random sinusoids, the training scenario's noise."]
    rows = [[k, json.dumps(v)] for k, v in config.items()]
    return _write_pages(folder, f"asvctl training run: {folder.name}", notes, ["setting", "value"], rows, figs)


# ---- a folder of logs (imported, `asvctl run`, `asvctl track`) ----------------------------------------------

def is_log_folder(folder: Path) -> bool:
    """A folder with Parquet logs directly in it and no compare folder below it."""
    folder = Path(folder)
    return folder.is_dir() and any(folder.glob("*.parquet")) and not any(folder.rglob("settings.json"))


def report_logs(folder: str | Path, svg: bool = False) -> dict[str, Path]:
    """A report of every log directly in ``folder`` (field logs from ``import`` or ``run``, or ``track``
    logs): the compare's metrics of each (``asvctl.metrics.log_metrics``; the tracking ones where the log
    has its reference), paths, errors and thrusts. ``svg``: each figure also as SVG."""
    with _svg(svg):
        return _report_logs(folder)


#: the metrics of a log folder's table: (key, heading, scale, format, needs the reference)
LOG_COLUMNS = [("mean_error", "mean error [m]", 1.0, "{:.4f}", True), ("rmse", "RMSE [m]", 1.0, "{:.4f}", True),
               ("heading_rmse", "heading RMSE [rad]", 1.0, "{:.4f}", True),
               ("max_error", "max error [m]", 1.0, "{:.3f}", True),
               ("mean_thrust", "mean thrust [N]", 1.0, "{:.3f}", False), ("e_ave", "E_ave [√N]", 1.0, "{:.3f}", False),
               ("thrust_rate", "thrust rate [N/step]", 1.0, "{:.3f}", False),
               ("power", "power proxy [N^1.5]", 1.0, "{:.2f}", False),
               ("compute_median_s", "compute median [ms]", 1e3, "{:.3f}", False)]


def _report_logs(folder: str | Path) -> dict[str, Path]:
    from .logs import REF, read_log
    from .metrics import log_metrics

    folder = Path(folder)
    logs = {}
    for path in sorted(folder.glob("*.parquet")):
        logs[path.stem] = read_log(path)  # a damaged one: a one-line error naming it, before anything is written
    from .logs import MEAS, STATE

    # beside a field log (its states are what was measured), a simulated log with measured columns is also
    # reported as measured: the same noise in both, like with like
    fielded = any((log.meta or {}).get("field_log") for log in logs.values())
    measured = {f"{name} (as measured)": type(log)(log.data.assign(**dict(zip(STATE, log.data[MEAS].T.to_numpy()))),
                                                   log.meta)
                for name, log in logs.items()
                if fielded and not (log.meta or {}).get("field_log") and all(c in log.data for c in MEAS)}
    rows, kinds = [], []
    for name, log in {**logs, **measured}.items():
        with_ref = all(c in log.data for c in REF)
        d = log.data if with_ref else log.data.assign(**{c: np.nan for c in REF})
        m = log_metrics(type(log)(d, log.meta)).as_dict()
        timed = "compute_time_s" in log.data  # an imported log has no compute time
        rows.append([name] + [fmt.format(m[key] * scale) if (with_ref or not needs) and (timed or key !=
                                                                                          "compute_median_s") else "–"
                              for key, _, scale, fmt, needs in LOG_COLUMNS])
        if name in measured:
            continue  # described with its log
        meta = log.meta or {}
        kind = ("run" if meta.get("live") else "imported" if meta.get("imported") else
                "field log" if meta.get("field_log") else "simulated")
        ctrl = (meta.get("controller") or {}).get("name", "?")
        kinds.append(f"{name}: {kind}, controller {ctrl}, {len(log.data)} steps"
                     + ("" if with_ref else " (no reference: effort metrics only)"))
    fig, (ax1, ax2, ax3) = _subplots(3, 1, figsize=(8, 10))
    for k, (name, log) in enumerate(logs.items()):
        d, color = log.data, f"C{k % 10}"
        ax1.plot(d.y, d.x, color=color, lw=1.0, label=name)
        if all(c in d for c in REF):
            ax1.plot(d.y_ref, d.x_ref, color=color, lw=0.8, ls="--")
            ax2.plot(d.t, np.hypot(d.x - d.x_ref, d.y - d.y_ref), color=color, lw=0.8, label=name)
        ax3.plot(d.t, np.abs(d[["f1", "f2", "f3", "f4"]].to_numpy()).sum(axis=1), color=color, lw=0.6, label=name)
    ax1.set(xlabel="y (east) [m]", ylabel="x (north) [m]", aspect="equal")
    ax1.legend(fontsize=7)
    ax2.set(xlabel="time [s]", ylabel="|p - p_d| [m]")
    ax3.set(xlabel="time [s]", ylabel="sum |f_i| [N]")
    figs = {"logs": _save(fig, folder / "logs.png")}
    captions = {"logs": "Each log: the path (solid) with its reference (dashed, where the log has one), north up "
                        "(top); the position error over time (middle); the total thrust over time (bottom)."}
    notes = [f"{len(logs)} log(s) in {folder}: " + "; ".join(kinds) + ".",
             "Metrics as compare computes them (asvctl.metrics.log_metrics, docs/metrics.md), over each whole log."]
    if measured:
        notes.append("A field log's states are what was measured (with its noise); a simulated log's are the true "
                     "states. The rows '(as measured)' take a simulated log's measured columns instead, to compare "
                     "like with like.")
    heads = ["log"] + [h for _, h, *_ in LOG_COLUMNS]
    return _write_pages(folder, f"asvctl report: {len(logs)} log(s) in {folder.name}", notes, heads, rows, figs,
                        captions)
