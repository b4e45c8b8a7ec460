"""Figures and tables of the visuomotor campaigns in a results folder (`drake-grasp plot DIR`).

    distances_ctr_<scenario>.png   final distance to the closest true grasp: INIT, CTR without and with noise
    distances_reg_<scenario>.png   REG vs REG+CTR (with noise when run, else without)
    success.png                    success rate [95 % Wilson interval] per scenario and method, without
                                   and with motion noise, the source's CTR and GPD marked
                                   (every figure also as .svg, for papers)
    success.md, success.csv        success rate [95 % Wilson interval] per scenario, method and noise,
                                   beside the source's CTR and GPD figures (UR5 robot experiments)
    comparison.md                  the same side by side: one row per scenario and noise, one column
                                   per method, the source's CTR / GPD last; a campaign run under
                                   another controller version than the folder's latest is marked
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from drake_grasp.core.store import ResultsStore
from drake_grasp.visuomotor.record import summarise

SOURCE = {"single": (97.5, 97.5), "clutter": (88.89, 94.79), "clutter-moving": (77.33, 22.45)}  # CTR, GPD
SCENARIO_ORDER = ("single", "clutter", "clutter-moving")
METHOD_ORDER = ("ctr", "reg", "reg+ctr", "gpd", "oracle")


def _load(run_dir, configs: dict | None = None) -> dict:
    """{(scenario, method, noisy): records} of the folder's visuomotor campaigns that have trials
    (and their configs into `configs`, if given)."""
    path = Path(run_dir) / "results.sqlite"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no results database (run `drake-grasp experiment visuomotor --out {run_dir}`)")
    store = ResultsStore(path, readonly=True)  # plotting never writes the store
    try:
        out = {}
        for c in store.campaigns(with_trials=True):
            if c.startswith("visuomotor/"):
                _, scenario, method, noise = c.split("/")
                out[(scenario, method, noise == "noise")] = store.records(c)
                if configs is not None:
                    configs[(scenario, method, noise == "noise")] = store.config(c) or {}
        return out
    finally:
        store.close()


def controller_version(config: dict) -> int | None:
    """The controller version a stored campaign config records (the typed form's `versions`, or
    the key of configs before it)."""
    return (config.get("versions") or {}).get("controller", config.get("controller_version"))


# Okabe & Ito's colour-blind-safe palette
OKABE_ITO = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442", "#000000")
METHOD_NAMES = {"ctr": "CTR", "reg": "REG", "reg+ctr": "REG+CTR", "gpd": "GPD-style", "oracle": "oracle"}


def _pyplot():
    # matplotlib is heavy and only the figures need it
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    """PNG at `path` and SVG beside it."""
    fig.savefig(path, dpi=120)
    fig.savefig(Path(path).with_suffix(".svg"), metadata={"Date": None})  # no date: a rerun writes the same file
    return path


def _hist(series: dict, title: str, path: Path) -> Path:
    plt = _pyplot()
    vals = [np.asarray(v, float) * 100 for v in series.values() if len(v)]
    top = max([float(np.percentile(v, 98)) for v in vals] + [1.0])
    bins = np.linspace(0, top, 25)
    fig, axes = plt.subplots(1, len(series), figsize=(4 * len(series), 3.4), sharey=True)
    axes = np.atleast_1d(axes)
    for i, (ax, (name, v)) in enumerate(zip(axes, series.items())):
        v = np.asarray(v, float) * 100
        colour = OKABE_ITO[i % len(OKABE_ITO)]
        ax.hist(np.clip(v, 0, top), bins=bins, color=colour, edgecolor="black", linewidth=0.3)
        if len(v):
            ax.axvline(v.mean(), color="black", linestyle="--", linewidth=1, label=f"mean {v.mean():.1f} cm")
            ax.legend(fontsize=7, loc="upper right")
        ax.set_title(f"{name} (n={len(v)})" if len(v) else f"{name} (no trials)", fontsize=9)
        ax.set_xlabel("distance to closest true grasp (cm)", fontsize=8)
        ax.grid(axis="y", color="0.85", linewidth=0.5)
        ax.set_axisbelow(True)
    axes[0].set_ylabel("trials")
    fig.suptitle(title + f" (distances over {top:.1f} cm counted in the last bin)", fontsize=10)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path


def success_chart(rows: list[dict], path: Path) -> Path:
    """Success rate per scenario and method, bars with their Wilson 95 % intervals, one panel per
    motion-noise setting; the source's CTR and GPD figures (no noise) as markers."""
    plt = _pyplot()
    panels = [noise for noise in (False, True) if any(r["motion_noise"] == noise for r in rows)]
    methods = [m for m in METHOD_ORDER if any(r["method"] == m for r in rows)]
    scenarios = [sc for sc in SCENARIO_ORDER if any(r["scenario"] == sc for r in rows)]
    cell = {(r["scenario"], r["method"], r["motion_noise"]): r for r in rows}
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 3.8), sharey=True, squeeze=False)
    w = 0.8 / max(len(methods), 1)
    for ax, noise in zip(axes[0], panels):
        x = np.arange(len(scenarios))
        for j, m in enumerate(methods):
            rs = [cell.get((sc, m, noise)) for sc in scenarios]
            v = np.array([np.nan if r is None or r["success_rate"] is None else 100 * r["success_rate"] for r in rs])
            lo = np.array([0 if r is None or r["ci95_low"] is None else 100 * r["ci95_low"] for r in rs])
            hi = np.array([0 if r is None or r["ci95_high"] is None else 100 * r["ci95_high"] for r in rs])
            xs = x - 0.4 + w * (j + 0.5)
            ax.bar(xs, np.nan_to_num(v), w, color=OKABE_ITO[j % len(OKABE_ITO)], edgecolor="black", linewidth=0.3,
                   label=METHOD_NAMES.get(m, m))
            ok = ~np.isnan(v)
            ax.errorbar(xs[ok], v[ok], yerr=[v[ok] - lo[ok], hi[ok] - v[ok]], fmt="none", ecolor="black",
                        elinewidth=0.8, capsize=2)
        if not noise:
            for k, (label, marker) in enumerate((("source CTR", "D"), ("source GPD", "v"))):
                src = [SOURCE.get(sc, (None, None))[k] for sc in scenarios]
                ax.scatter([xi for xi, s_ in zip(x, src) if s_ is not None], [s_ for s_ in src if s_ is not None],
                           marker=marker, s=28, color="white", edgecolor="black", zorder=5, label=label)
        ax.set_xticks(x, scenarios)
        ax.set_xlabel("scenario")
        ax.set_ylim(0, 118)
        ax.set_yticks(range(0, 101, 20))
        ax.grid(axis="y", color="0.85", linewidth=0.5)
        ax.set_axisbelow(True)
        ax.set_title("with motion noise" if noise else "no motion noise", fontsize=9)
    axes[0][0].set_ylabel("success rate (%)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 7), fontsize=7, frameon=False)
    fig.suptitle("Success per scenario and method (bars: Wilson 95 % intervals)", fontsize=10)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    _save(fig, path)
    plt.close(fig)
    return path


def _kinds(kinds: dict) -> str:
    """'closed on nothing 33, two lifted 2' (most first; `failure_kind`'s names)."""
    return ", ".join(f"{k} {n}" for k, n in sorted(kinds.items(), key=lambda kv: (-kv[1], kv[0])))


def figures(runs: dict, folder) -> list[str]:
    """The distance histograms of `runs` (`_load`'s) and the success chart into `folder` (PNG and
    SVG); returns the PNGs' paths."""
    folder = Path(folder)
    files = []
    fin = lambda recs: [r["final_distance_m"] for r in recs if r.get("final_distance_m") is not None]  # noqa: E731
    for sc in SCENARIO_ORDER:
        clean, noisy = runs.get((sc, "ctr", False)), runs.get((sc, "ctr", True))
        if clean or noisy:
            base = clean or noisy
            series = {"INIT": [r["init_distance_m"] for r in base if r.get("init_distance_m") is not None]}
            series["CTR, no noise"] = fin(clean or [])
            series["CTR, with noise"] = fin(noisy or [])
            files.append(str(_hist(series, f"{sc}: controller", folder / f"distances_ctr_{sc}.png")))
        for noise in (True, False):
            reg, regctr = runs.get((sc, "reg", noise)), runs.get((sc, "reg+ctr", noise))
            if reg or regctr:
                files.append(str(_hist({"REG": fin(reg or []), "REG+CTR": fin(regctr or [])},
                                       f"{sc}: one-shot vs one-shot + closed loop ({'with' if noise else 'no'} noise)",
                                       folder / f"distances_reg_{sc}.png")))
                break
    files.append(str(success_chart(success_rows(runs), folder / "success.png")))
    return files


def success_rows(runs: dict) -> list[dict]:
    """success.csv's rows: one per campaign, in scenario, method, noise order."""
    rows = []
    for (sc, m, noise), recs in sorted(runs.items(), key=lambda kv: (SCENARIO_ORDER.index(kv[0][0]),
                                                                       METHOD_ORDER.index(kv[0][1]), kv[0][2])):
        s = summarise(recs)
        src = SOURCE.get(sc, (None, None))
        rows.append({"scenario": sc, "method": m, "motion_noise": noise, "trials": s["trials"],
                     "success_rate": s["success_rate"], "ci95_low": s["success_rate_ci95"][0],
                     "ci95_high": s["success_rate_ci95"][1], "mean_final_distance_m": s["mean_final_distance_m"],
                     "failures": _kinds(s["failure_kinds"]), "source_ctr": src[0], "source_gpd": src[1]})
    return rows


def success_markdown(rows: list[dict]) -> str:
    """success.md."""
    md = ["| scenario | method | motion noise | trials | success [95 % CI] | mean final distance | failures | source CTR | source GPD |",
          "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        pct = lambda v: "n/a" if v is None else f"{100 * v:.1f}"  # noqa: E731
        dist = "n/a" if r["mean_final_distance_m"] is None else f"{100 * r['mean_final_distance_m']:.1f} cm"
        md.append(f"| {r['scenario']} | {r['method']} | {'yes' if r['motion_noise'] else 'no'} | {r['trials']} | "
                  f"{pct(r['success_rate'])} % [{pct(r['ci95_low'])}, {pct(r['ci95_high'])}] | {dist} | {r['failures']} | "
                  f"{r['source_ctr']} % | {r['source_gpd']} % |")
    return "\n".join(md) + ("\n\nSource: the poster's UR5 robot experiments (CTR vs GPD), "
                            "not simulation; here every outcome is judged by the physics simulation.\n")


def make_report(run_dir) -> dict:
    run_dir = Path(run_dir)
    configs = {}
    runs = _load(run_dir, configs)
    if not runs:
        raise ValueError(f"{run_dir}: no visuomotor campaigns in results.sqlite")
    files = figures(runs, run_dir)
    rows = success_rows(runs)
    with open(run_dir / "success.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (run_dir / "success.md").write_text(success_markdown(rows))
    (run_dir / "comparison.md").write_text(_comparison(rows, configs))
    files += [str(run_dir / "success.md"), str(run_dir / "success.csv"), str(run_dir / "comparison.md")]
    return {"files": files, "rows": rows}


def _comparison(rows: list[dict], configs: dict) -> str:
    """CTR beside the baselines, one row per scenario and noise: success [95 % Wilson] (trials)."""
    versions = {k: controller_version(c) for k, c in configs.items()}
    latest = max((v for v in versions.values() if v is not None), default=None)
    methods = [m for m in METHOD_ORDER if any(r["method"] == m for r in rows)]
    cell = {(r["scenario"], r["motion_noise"], r["method"]): r for r in rows}
    names = METHOD_NAMES
    md = ["| scenario | motion noise | " + " | ".join(names[m] for m in methods) + " | source CTR / GPD |",
          "|---|---|" + "---|" * len(methods) + "---|"]
    marked = False
    for sc in SCENARIO_ORDER:
        for noise in (False, True):
            if not any((sc, noise, m) in cell for m in methods):
                continue
            cells = []
            for m in methods:
                r = cell.get((sc, noise, m))
                if r is None or r["success_rate"] is None:
                    cells.append("")
                    continue
                v = versions.get((sc, m, noise))
                mark = f" (v{v})" if v != latest else ""
                marked = marked or bool(mark)
                cells.append(f"{100 * r['success_rate']:.1f} % [{100 * r['ci95_low']:.1f}, {100 * r['ci95_high']:.1f}] "
                             f"({r['trials']}){mark}")
            src = SOURCE.get(sc)
            md.append(f"| {sc} | {'yes' if noise else 'no'} | " + " | ".join(cells)
                      + f" | {'' if src is None or noise else f'{src[0]} / {src[1]}'} |")
    notes = ["", "Success [95 % Wilson interval] (trials); every outcome judged by the physics simulation. "
             "Source: the poster's UR5 robot experiments (no motion-noise condition)."]
    if marked:
        notes.append(f"(vN): run under controller version N, not this folder's latest ({latest}).")
    return "\n".join(md + notes) + "\n"
