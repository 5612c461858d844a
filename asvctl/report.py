"""Figures and a report (HTML with embedded images, and Markdown) from a compare folder.

Reads only files: ``settings.json``, ``summary.parquet`` and the per-run logs.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import InputError
from .fileio import atomic_output, atomic_write_text
from .logs import read_log

#: the paper's simulation figures (SPEC §11), shown where our setting matches
PAPER = {
    ("drl", "mean_error"): 0.068, ("nmpc", "mean_error"): 0.146,
    ("drl", "e_ave"): 1.917, ("nmpc", "e_ave"): 2.018,
    ("drl", "compute_median_s"): 100e-6, ("nmpc", "compute_median_s"): 1e-3,
}
COLUMNS = [("mean_error", "mean error [m]", 1.0, "{:.4f}"), ("rmse", "RMSE [m]", 1.0, "{:.4f}"),
           ("heading_rmse", "heading RMSE [rad]", 1.0, "{:.4f}"), ("e_ave", "E_ave [N]", 1.0, "{:.3f}"),
           ("compute_median_s", "compute median [ms]", 1e3, "{:.3f}"), ("compute_p99_s", "compute p99 [ms]", 1e3, "{:.3f}")]


def load_compare(folder: str | Path):
    """Settings, summary table and logs (``{(controller, repeat): Log}``) of a compare folder."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder} is not a folder; pass the --out folder of `asvctl compare`")
    sfile = folder / "settings.json"
    try:
        settings = json.loads(sfile.read_text()) if sfile.is_file() else {}
    except json.JSONDecodeError:
        settings = {}
    if settings.get("schema") != "asvctl.compare/1" or not (folder / "summary.parquet").is_file():
        raise InputError(f"{folder} is not a compare folder (no settings.json of schema asvctl.compare/1 and "
                         "summary.parquet); run `asvctl compare ... --out FOLDER` first")
    summary = pd.read_parquet(folder / "summary.parquet")
    logs = {}
    name = settings["trajectory_name"]
    for c in settings["controllers"]:
        for r in range(settings["repeats"]):
            path = folder / f"{c}-{name}-{r}.parquet"
            if not path.is_file():
                raise InputError(f"{folder}: log {path.name} is missing; rerun `asvctl compare`")
            logs[(c, r)] = read_log(path, required=["t", "x", "y", "psi", "f1", "f2", "f3", "f4", "x_ref", "y_ref"])
    return settings, summary, logs


def _figures(settings, summary, logs, out: Path) -> dict[str, Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ctrls = settings["controllers"]
    colors = {c: f"C{i}" for i, c in enumerate(ctrls)}
    paths = {}
    first = logs[(ctrls[0], 0)].data

    fig, ax = plt.subplots(figsize=(8, 5))
    ax.plot(first.x_ref, first.y_ref, "k--", lw=1.5, label="reference")
    for c in ctrls:
        d = logs[(c, 0)].data
        ax.plot(d.x, d.y, color=colors[c], lw=1.2, label=c)
    ax.set(xlabel="x [m]", ylabel="y [m] (to starboard)", title="trajectories (repeat 0)", aspect="equal")
    ax.invert_yaxis()
    ax.legend()
    paths["trajectories"] = _save(fig, out / "trajectories.png")

    fig, ax = plt.subplots(figsize=(8, 4))
    for c in ctrls:
        errs = [np.hypot(logs[(c, r)].data.x - logs[(c, r)].data.x_ref, logs[(c, r)].data.y - logs[(c, r)].data.y_ref)
                for r in range(settings["repeats"])]
        n = min(len(e) for e in errs)
        e = np.mean([np.asarray(x)[:n] for x in errs], axis=0)
        ax.plot(logs[(c, 0)].data.t[:n], e, color=colors[c], label=f"{c} (mean of {len(errs)} repeats)")
    ax.set(xlabel="t [s]", ylabel="position error [m]", title="position error over time")
    ax.legend()
    paths["error"] = _save(fig, out / "error.png")

    fig, axes = plt.subplots(len(ctrls), 1, figsize=(8, 2.4 * len(ctrls)), sharex=True, squeeze=False)
    for ax, c in zip(axes[:, 0], ctrls):
        d = logs[(c, 0)].data
        for i, f in enumerate(("f1", "f2", "f3", "f4")):
            ax.plot(d.t, d[f], lw=0.9, label=["f1 left", "f2 right", "f3 bow", "f4 stern"][i])
        ax.set(ylabel="thrust [N]", title=f"{c}: thruster forces (repeat 0)")
    axes[0, 0].legend(ncol=4, fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    paths["thrust"] = _save(fig, out / "thrust.png")

    runs = summary[summary["repeat"] != "aggregate"]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, (key, label) in zip(axes, (("mean_error", "mean error [m]"), ("e_ave", "E_ave [N]"))):
        means = [runs[runs.controller == c][key].mean() for c in ctrls]
        stds = [runs[runs.controller == c][key].std(ddof=0) for c in ctrls]
        ax.bar(ctrls, means, yerr=stds, color=[colors[c] for c in ctrls], capsize=4)
        ax.set(ylabel=label, title=f"{label} (mean ± std over repeats)")
    paths["metrics"] = _save(fig, out / "metrics.png")
    return paths


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


def _paper_matches(settings) -> bool:
    return settings["trajectory_name"] == "sinusoid" and settings["scenario"].get("name") == "paper"


def _tables(settings, summary):
    """Rows of the metrics table: (controller, [cells]) plus the paper's row where it applies."""
    agg = summary[summary["repeat"] == "aggregate"].set_index("controller")
    rows = []
    for c in settings["controllers"]:
        rows.append((c, [fmt.format(agg.loc[c, key] * scale) for key, _, scale, fmt in COLUMNS]))
    paper_rows = []
    if _paper_matches(settings):
        for c in settings["controllers"]:
            if any((c, key) in PAPER for key, *_ in COLUMNS):
                paper_rows.append((f"paper: {c}", [fmt.format(PAPER[(c, key)] * scale) if (c, key) in PAPER else "–"
                                                  for key, _, scale, fmt in COLUMNS]))
    return rows, paper_rows


def report(folder: str | Path) -> dict[str, Path]:
    """Write PNG figures, ``report.md`` and a self-contained ``report.html`` into ``folder``."""
    folder = Path(folder)
    settings, summary, logs = load_compare(folder)
    figs = _figures(settings, summary, logs, folder)
    rows, paper_rows = _tables(settings, summary)
    heads = ["controller"] + [label for _, label, _, _ in COLUMNS]
    traj = settings["trajectory_name"]
    sc = settings["scenario"].get("name")
    title = f"asvctl report: {', '.join(settings['controllers'])} on {traj} ({sc}, {settings['repeats']} repeats)"
    vessel_note = settings.get("vessel_file") or "Roboat defaults"
    policy_note = settings.get("policy") or "–"
    notes = [f"Vessel: {vessel_note}. Policy: {policy_note}. Base seed {settings['seed']}; every controller of a "
             "repeat faced the same wind, wave, current and noise draws.",
             "Mean error = mean of |p - p_d| over the run; E_ave = sqrt(mean_t sum_i |f_i|); compute = controller "
             "wall time per step on this machine."]
    if paper_rows:
        notes.append("Rows marked 'paper:' are the published simulation figures (Wang et al.: sinusoid with wind, "
                     "waves and current; compute times measured on the vessel's computer), shown because the "
                     "setting matches; see docs/results.md for how the settings differ in detail.")
    else:
        notes.append("The paper reports simulation figures only for the sinusoid under disturbances, so none are "
                     "shown beside this setting.")
    md = [f"# {title}", ""] + [f"- {n}" for n in notes] + ["", "| " + " | ".join(heads) + " |",
                                                           "|" + "---|" * len(heads)]
    md += ["| " + " | ".join([name, *cells]) + " |" for name, cells in rows + paper_rows]
    md += [""] + [f"![{k}]({p.name})" for k, p in figs.items()] + [""]
    atomic_write_text(folder / "report.md", "\n".join(md))
    imgs = "\n".join(f'<figure><img alt="{k}" src="data:image/png;base64,{base64.b64encode(p.read_bytes()).decode()}">'
                     f"<figcaption>{k}</figcaption></figure>" for k, p in figs.items())
    trs = "\n".join("<tr>" + "".join(f"<td>{html.escape(x)}</td>" for x in [name, *cells]) + "</tr>"
                    for name, cells in rows + paper_rows)
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;max-width:980px;margin:2em auto;color:#222}}
table{{border-collapse:collapse}}td,th{{border:1px solid #bbb;padding:4px 8px;text-align:right}}
td:first-child{{text-align:left}}img{{max-width:100%}}figure{{margin:1.5em 0}}</style></head>
<body><h1>{html.escape(title)}</h1>
<ul>{''.join(f'<li>{html.escape(n)}</li>' for n in notes)}</ul>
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
    atomic_write_text(folder / "report.html", page)
    return {"html": folder / "report.html", "md": folder / "report.md", **figs}
