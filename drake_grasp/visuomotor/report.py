"""Figures and tables of the visuomotor campaigns in a results folder (`drake-grasp plot DIR`).

    distances_ctr_<scenario>.png   final distance to the closest true grasp: INIT, CTR without and with noise
    distances_reg_<scenario>.png   REG vs REG+CTR (with noise when run, else without)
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
    """{(scenario, method, noisy): records} of the folder's visuomotor campaigns (and their configs
    into `configs`, if given)."""
    path = Path(run_dir) / "results.sqlite"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no results database (run `drake-grasp experiment visuomotor --out {run_dir}`)")
    store = ResultsStore(path)
    try:
        out = {}
        for c in store.campaigns():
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


def _hist(series: dict, title: str, path: Path) -> Path:
    # matplotlib is heavy and only the figures need it
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vals = [np.asarray(v, float) * 100 for v in series.values() if len(v)]
    top = max([float(np.percentile(v, 98)) for v in vals] + [1.0])
    bins = np.linspace(0, top, 25)
    fig, axes = plt.subplots(1, len(series), figsize=(4 * len(series), 3.2), sharey=True)
    axes = np.atleast_1d(axes)
    for ax, (name, v) in zip(axes, series.items()):
        v = np.asarray(v, float) * 100
        ax.hist(np.clip(v, 0, top), bins=bins, color="tab:blue")
        ax.set_title(f"{name} (n={len(v)}, mean {v.mean():.1f} cm)" if len(v) else f"{name} (no trials)", fontsize=9)
        ax.set_xlabel("distance to the closest true grasp (cm)")
    axes[0].set_ylabel("trials")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _kinds(kinds: dict) -> str:
    """'closed on nothing 33, two lifted 2' (most first; `failure_kind`'s names)."""
    return ", ".join(f"{k} {n}" for k, n in sorted(kinds.items(), key=lambda kv: (-kv[1], kv[0])))


def make_report(run_dir) -> dict:
    run_dir = Path(run_dir)
    configs = {}
    runs = _load(run_dir, configs)
    if not runs:
        raise ValueError(f"{run_dir}: no visuomotor campaigns in results.sqlite")
    files = []
    fin = lambda recs: [r["final_distance_m"] for r in recs if r.get("final_distance_m") is not None]  # noqa: E731
    for sc in SCENARIO_ORDER:
        clean, noisy = runs.get((sc, "ctr", False)), runs.get((sc, "ctr", True))
        if clean or noisy:
            base = clean or noisy
            series = {"INIT": [r["init_distance_m"] for r in base if r.get("init_distance_m") is not None]}
            series["CTR, no noise"] = fin(clean or [])
            series["CTR, with noise"] = fin(noisy or [])
            files.append(str(_hist(series, f"{sc}: controller", run_dir / f"distances_ctr_{sc}.png")))
        for noise in (True, False):
            reg, regctr = runs.get((sc, "reg", noise)), runs.get((sc, "reg+ctr", noise))
            if reg or regctr:
                files.append(str(_hist({"REG": fin(reg or []), "REG+CTR": fin(regctr or [])},
                                       f"{sc}: one-shot vs one-shot + closed loop ({'with' if noise else 'no'} noise)",
                                       run_dir / f"distances_reg_{sc}.png")))
                break
    rows = []
    for (sc, m, noise), recs in sorted(runs.items(), key=lambda kv: (SCENARIO_ORDER.index(kv[0][0]),
                                                                       METHOD_ORDER.index(kv[0][1]), kv[0][2])):
        s = summarise(recs)
        src = SOURCE.get(sc, (None, None))
        rows.append({"scenario": sc, "method": m, "motion_noise": noise, "trials": s["trials"],
                     "success_rate": s["success_rate"], "ci95_low": s["success_rate_ci95"][0],
                     "ci95_high": s["success_rate_ci95"][1], "mean_final_distance_m": s["mean_final_distance_m"],
                     "failures": _kinds(s["failure_kinds"]), "source_ctr": src[0], "source_gpd": src[1]})
    with open(run_dir / "success.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    md = ["| scenario | method | motion noise | trials | success [95 % CI] | mean final distance | failures | source CTR | source GPD |",
          "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        pct = lambda v: "n/a" if v is None else f"{100 * v:.1f}"  # noqa: E731
        dist = "n/a" if r["mean_final_distance_m"] is None else f"{100 * r['mean_final_distance_m']:.1f} cm"
        md.append(f"| {r['scenario']} | {r['method']} | {'yes' if r['motion_noise'] else 'no'} | {r['trials']} | "
                  f"{pct(r['success_rate'])} % [{pct(r['ci95_low'])}, {pct(r['ci95_high'])}] | {dist} | {r['failures']} | "
                  f"{r['source_ctr']} % | {r['source_gpd']} % |")
    (run_dir / "success.md").write_text("\n".join(md) + "\n\nSource: the poster's UR5 robot experiments (CTR vs GPD), "
                                        "not simulation; here every outcome is judged by the physics simulation.\n")
    (run_dir / "comparison.md").write_text(_comparison(rows, configs))
    files += [str(run_dir / "success.md"), str(run_dir / "success.csv"), str(run_dir / "comparison.md")]
    return {"files": files, "rows": rows}


def _comparison(rows: list[dict], configs: dict) -> str:
    """CTR beside the baselines, one row per scenario and noise: success [95 % Wilson] (trials)."""
    versions = {k: controller_version(c) for k, c in configs.items()}
    latest = max((v for v in versions.values() if v is not None), default=None)
    methods = [m for m in METHOD_ORDER if any(r["method"] == m for r in rows)]
    cell = {(r["scenario"], r["motion_noise"], r["method"]): r for r in rows}
    names = {"ctr": "CTR", "reg": "REG", "reg+ctr": "REG+CTR", "gpd": "GPD-style", "oracle": "oracle"}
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
