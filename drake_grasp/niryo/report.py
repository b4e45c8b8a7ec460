"""Figures and tables of a Niryo campaign (the source's figures 15-18 and tables 1-3), and the
side-by-side with the source's numbers. Everything is computed from the results database."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drake_grasp.niryo.metrics import summarise  # noqa: E402
from drake_grasp.core.errors import DrakeGraspError  # noqa: E402
from drake_grasp.core.store import ResultsStore  # noqa: E402

SOURCE = {  # Niryo report, tables 1-3 (NVIDIA Jetson Nano)
    "perpendicular": {"gsr": 83.0, "cr": 62.0},
    "lateral": {"gsr": 33.0, "cr": 29.0},
    "inference_s": 0.46,
    "pose_generation_s": 0.49,
}


def _pct(v):
    return "—" if v is None else f"{v:.1f} %"


def _ci(ci):
    return "—" if ci is None or ci[0] is None else f"[{ci[0]:.1f}, {ci[1]:.1f}]"


# Okabe & Ito's colour-blind-safe palette
OKABE_ITO = {"blue": "#0072B2", "orange": "#E69F00", "sky": "#56B4E9", "green": "#009E73", "yellow": "#F0E442",
             "vermillion": "#D55E00", "purple": "#CC79A7", "black": "#000000"}
METRIC_NAMES = {"gsr": "Grasp Success Rate", "cr": "Completion Rate"}


def bar_chart(summary: dict, metric: str, title: str, path: Path) -> Path:
    """One of the source's figures 15-18: the metric per (object, pose) with its Wilson 95 %
    interval; written as PNG at `path` and as SVG beside it (for papers). Returns the PNG's path."""
    groups = list(summary["groups"].values())
    labels = [f"{g['object']}\n{g['pose']}" for g in groups]
    vals, lo, hi, ns = [], [], [], []
    for g in groups:
        r = g[metric]
        v = r["rate"]
        vals.append(np.nan if v is None else 100 * v)
        lo.append(0 if v is None else 100 * (v - r["ci95"][0]))
        hi.append(0 if v is None else 100 * (r["ci95"][1] - v))
        ns.append(r["n"])
    fig, ax = plt.subplots(figsize=(max(6.5, 0.75 * len(groups) + 2), 4.2))
    x = np.arange(len(groups))
    ax.bar(x, np.nan_to_num(vals), color=OKABE_ITO["blue"] if metric == "gsr" else OKABE_ITO["orange"],
           edgecolor="black", linewidth=0.4)
    ax.errorbar(x, np.nan_to_num(vals), yerr=[lo, hi], fmt="none", ecolor="black", elinewidth=1, capsize=3,
                label="Wilson 95 % interval")
    for xi, v, n in zip(x, vals, ns):  # the interval's denominator: trials (GSR) or successful grasps (CR)
        ax.text(xi, 2, "n/a" if np.isnan(v) else f"n={n}", ha="center", fontsize=6.5,
                color="white" if metric == "gsr" and v >= 8 else "black")  # legible on the bar's colour
    ax.set_xticks(x, labels, fontsize=7)
    ax.set_xlim(-0.6, len(groups) - 0.4)
    ax.set_ylim(0, 118)  # room above 100 % for the legend
    ax.set_yticks(range(0, 101, 20))
    ax.set_xlabel("object / rest pose")
    ax.set_ylabel(f"{METRIC_NAMES[metric]} (%)")
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper right", fontsize=7, framealpha=0.9)
    ax.grid(axis="y", color="0.85", linewidth=0.5)
    ax.set_axisbelow(True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    fig.savefig(Path(path).with_suffix(".svg"), metadata={"Date": None})  # no date: a rerun writes the same file
    plt.close(fig)
    return path


def figures(summaries: dict, folder) -> list[Path]:
    """The source's figures 15-18 of `summaries` (`summaries_of`'s) into `folder`, PNG and SVG;
    returns the PNGs' paths."""
    folder = Path(folder)
    written = []
    for name, fig_gsr, fig_cr in (("perpendicular", 15, 16), ("lateral", 17, 18)):
        if name in summaries:
            written.append(bar_chart(summaries[name], "gsr", f"Fig. {fig_gsr}: GSR per object and pose, {name} GDP", folder / f"gsr_{name}.png"))
            written.append(bar_chart(summaries[name], "cr", f"Fig. {fig_cr}: CR per object and pose, {name} GDP", folder / f"cr_{name}.png"))
    return written


def agreement_section(summaries: dict) -> list[str]:
    """Markdown lines: per-scene agreement (niryo.metrics.agreement) per GDP set, and the cells
    whose trials differ with their outcomes."""
    md = ["", "## Per-scene agreement", "",
          "Cells (object, pose, GDP) whose trials all end the same way; 100 % means the trials of each cell repeat one outcome.",
          "", "| GDP | cells | cells that agree | per-scene agreement |", "|---|---|---|---|"]
    for name in ("perpendicular", "lateral", "all"):
        if name in summaries:
            a = summaries[name]["agreement"]
            md.append(f"| {name} | {a['cells']} | {a['agreeing']} | {_pct(None if a['fraction'] is None else 100 * a['fraction'])} |")
    mixed = summaries["all"]["agreement"]["mixed"] if "all" in summaries else {}
    if mixed:
        md += ["", "| cell with differing trials | outcomes |", "|---|---|"]
        md += [f"| {k} | {', '.join(f'{o} {n}' for o, n in v.items())} |" for k, v in mixed.items()]
    return md


class PlotError(DrakeGraspError, ValueError):
    """A store with nothing a plot could honestly show."""


def summaries_of(records: list[dict]) -> dict:
    """The summaries the tables and figures show: perpendicular, lateral (left and right), all."""
    sets = {
        "perpendicular": [r for r in records if r["gdp"] == "perpendicular"],
        "lateral": [r for r in records if r["gdp"] in ("left", "right")],
        "all": records,
    }
    return {k: summarise(v) for k, v in sets.items() if v}


def summary_rows(summaries: dict) -> list[dict]:
    """Tables 1-2 (summary.csv): one row per GDP set, beside the source's numbers."""
    rows = []
    for name in ("perpendicular", "lateral"):
        if name in summaries:
            s = summaries[name]
            rows.append({"gdp": name, "trials": s["trials"], "mean_gsr": s["mean_gsr"], "mean_gsr_ci95": s["mean_gsr_ci95"],
                         "mean_cr": s["mean_cr"], "pooled_cr": s["pooled_cr"], "pooled_cr_ci95": s["pooled_cr_ci95"],
                         "source_gsr": SOURCE[name]["gsr"], "source_cr": SOURCE[name]["cr"]})
    return rows


def markdown(summaries: dict) -> str:
    """tables/report.md: tables 1-3, the failures, the rates per object and pose."""
    rows = summary_rows(summaries)
    t = summaries["all"]
    md = ["# Niryo GR-ConvNet protocol: results", ""]
    for i, r in enumerate(rows, 1):
        md += [f"## Table {i}: {r['gdp']} GDP ({r['trials']} trials)", "",
               "| metric | this simulation | 95 % CI | source (real robot) |", "|---|---|---|---|",
               f"| Grasp Success Rate | {_pct(r['mean_gsr'])} | {_ci(r['mean_gsr_ci95'])} | {r['source_gsr']:.0f} % |",
               f"| Grasp Completion Rate (mean of scenes) | {_pct(r['mean_cr'])} | — | {r['source_cr']:.0f} % |",
               f"| Grasp Completion Rate (pooled) | {_pct(r['pooled_cr'])} | {_ci(r['pooled_cr_ci95'])} | |", ""]
    inf, pg = t["inference_ms"], t["pose_generation_ms"]
    fmt = lambda v: "—" if v is None else f"{v / 1000:.3f}"  # noqa: E731
    md += ["## Table 3: execution times (s)", "", "| measure | mean | p95 | source (Jetson Nano) |", "|---|---|---|---|",
           f"| Inference Time | {fmt(inf['mean'])} | {fmt(inf['p95'])} | {SOURCE['inference_s']} |",
           f"| 6DOF Grasp Pose Generation Time | {fmt(pg['mean'])} | {fmt(pg['p95'])} | {SOURCE['pose_generation_s']} |", "",
           "## Failures (all trials)", "", "| reason | trials |", "|---|---|"]
    md += [f"| {k} | {v} |" for k, v in t["failures"].items()] or ["| none | 0 |"]
    md += ["", "## Per object and pose", "", "| GDP | object | pose | trials | GSR | CR |", "|---|---|---|---|---|---|"]
    for name in ("perpendicular", "lateral"):
        if name in summaries:
            for g in summaries[name]["groups"].values():
                gsr = g["gsr"]["rate"]
                cr = g["cr"]["rate"]
                md.append(f"| {name} | {g['object']} | {g['pose']} | {g['trials']} | {_pct(None if gsr is None else 100 * gsr)} | "
                          f"{_pct(None if cr is None else 100 * cr)} |")
    md += agreement_section(summaries)
    return "\n".join(md) + "\n"


def make_report(run_dir) -> dict:
    """Writes plots/ and tables/ into run_dir from its results.sqlite; returns the summaries."""
    run_dir = Path(run_dir)
    db = run_dir / "results.sqlite"
    if not db.exists():
        raise FileNotFoundError(f"{db}: no results database (run `drake-grasp experiment niryo --out {run_dir}`)")
    store = ResultsStore(db, readonly=True)
    # the GR-ConvNet campaign ("niryo") when other detectors' campaigns share the store
    # (niryo.detector_report compares them side by side)
    records = store.records("niryo") if "niryo" in store.campaigns() else store.records()
    store.close()
    if not records:
        raise ValueError(f"{db}: no finished trials yet")
    errors = [r for r in records if str(r.get("failure") or "").startswith("error")]
    if len(errors) == len(records):
        raise PlotError(f"{db}: all {len(records)} trials are errors (the first: {errors[0]['failure'][:200]}); "
                        "there is no outcome to plot: fix the cause, then rerun them with --resume --retry-errors")
    if errors:
        print(f"warning: {db}: {len(errors)} of {len(records)} trials are errors, counted as failed grasps "
              "(rerun them with --resume --retry-errors)", file=sys.stderr)
    plots, tables = run_dir / "plots", run_dir / "tables"
    plots.mkdir(exist_ok=True)
    tables.mkdir(exist_ok=True)
    summaries = summaries_of(records)
    written = figures(summaries, plots)
    rows = summary_rows(summaries)
    t = summaries["all"]
    inf, pg = t["inference_ms"], t["pose_generation_ms"]
    (tables / "report.md").write_text(markdown(summaries))
    with open(tables / "summary.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["gdp", "trials", "mean_gsr", "gsr_ci_lo", "gsr_ci_hi", "mean_cr", "pooled_cr", "pooled_cr_ci_lo",
                    "pooled_cr_ci_hi", "source_gsr", "source_cr"])
        for r in rows:
            w.writerow([r["gdp"], r["trials"], r["mean_gsr"], *r["mean_gsr_ci95"], r["mean_cr"], r["pooled_cr"],
                        *r["pooled_cr_ci95"], r["source_gsr"], r["source_cr"]])
    with open(tables / "times.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["measure", "mean_ms", "p95_ms", "n", "source_s"])
        w.writerow(["inference", inf["mean"], inf["p95"], inf["n"], SOURCE["inference_s"]])
        w.writerow(["pose_generation", pg["mean"], pg["p95"], pg["n"], SOURCE["pose_generation_s"]])
    with open(tables / "trials.csv", "w", newline="") as f:
        keys = ["key", "object", "pose", "gdp", "trial", "seed", "success", "completed", "failure", "inference_ms",
                "pose_generation_ms", "ik_ms", "sim_time_s", "wall_time_s"]
        w = csv.DictWriter(f, keys, extrasaction="ignore")
        w.writeheader()
        for r in records:
            w.writerow(r)
    (tables / "summary.json").write_text(json.dumps({k: {kk: vv for kk, vv in v.items()} for k, v in summaries.items()}, indent=1))
    return {"summaries": summaries, "plots": [str(p) for p in written], "tables": str(tables)}
