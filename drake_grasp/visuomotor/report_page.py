"""The report page of a visuomotor results folder (`drake-grasp report RUN_DIR`): provenance of
every campaign, the success and comparison tables as `drake-grasp plot` writes them, the success
chart and distance histograms, the trials table, the failure gallery and Meshcat replays.

The store keeps no images: a gallery card is its trial re-simulated from the stored spec and seed
under the stored campaign's config and weights (found in models/ by the SHA-256s the config
records, as analysis/replay.py does), at the plant step the stored trial ended with (a trial stored
with a physics retry is rerun at RETRY_TIME_STEP). It shows the last depth image the policy was
given and, from above, the hand where the approach ended among the scene's true grasps. At most
`gallery` trials are re-simulated, spread over the failure kinds and campaigns; every
re-simulation's outcome is set beside the stored one.
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from drake_grasp.core import report_page as rp
from drake_grasp.visuomotor.record import failure_kind
from drake_grasp.visuomotor.report import (
    METHOD_ORDER, SCENARIO_ORDER, SOURCE, _comparison, figures, success_markdown, success_rows,
)

PREFIX = "visuomotor/"
SUCCESS_SAMPLES = 3


def _campaign_of(key_or_record) -> str:
    r = key_or_record
    return f"{PREFIX}{r['scenario']}/{r['method']}/{'noise' if r['motion_noise'] else 'clean'}"


def load(store) -> tuple[dict, dict, dict]:
    """({(scenario, method, noisy): records}, {same key: stored config}, {campaign: rows}) of the
    store's visuomotor campaigns that have trials."""
    runs, configs, rows = {}, {}, {}
    for c in store.campaigns(with_trials=True):
        if c.startswith(PREFIX):
            _, scenario, method, noise = c.split("/")
            k = (scenario, method, noise == "noise")
            rows[c] = store.rows(c)
            runs[k] = [json.loads(r[2]) for r in rows[c]]
            configs[k] = store.config(c) or {}
    return runs, configs, rows


def outcomes(store) -> dict[str, dict[str, bool]]:
    """{campaign: {trial key: success}} without error trials (analysis/compare.py's `outcomes`,
    keyed by the trial's key)."""
    from drake_grasp.visuomotor.analysis.compare import outcomes as by_trial

    return {c: {f"{c[len(PREFIX):]}/{t:04d}": ok for t, ok in by_trial(store, c).items()}
            for c in store.campaigns() if c.startswith(PREFIX)}


def trial_spec(run_dir, campaign: str, identity: dict, spec: dict):
    """The stored trial's VisuomotorSpec: its scene and seed from the stored spec, the controller,
    policy and noise settings from the campaign's stored config, the weights those in models/ whose
    SHA-256s the config records (else the stored spec's). Returns (spec, note)."""
    from drake_grasp.visuomotor.config import config_of_identity
    from drake_grasp.visuomotor.migrate import is_typed
    from drake_grasp.visuomotor.trial import VisuomotorSpec, stored_campaign_weights

    note = ""
    try:
        weights = stored_campaign_weights(run_dir, campaign)
    except ValueError as e:
        weights, note = spec.get("weights"), f"weights: {e}"
    if not is_typed(identity):
        from drake_grasp.visuomotor.config import VisuomotorConfig

        cfg, note = VisuomotorConfig(), (note + "; " if note else "") + "untyped stored config: default settings"
    else:
        cfg = config_of_identity(identity, weights or ())
    return VisuomotorSpec(spec["scenario"], spec["method"], int(spec["trial"]), int(spec["seed"]),
                          int(spec["iterations"]), bool(spec["motion_noise"]), tuple(weights) if weights else None,
                          cfg.controller, cfg.policy, cfg.noise_model), note


def resimulate(run_dir, campaign: str, identity: dict, spec: dict, stored: dict, record_html=None):
    """Reruns a stored trial; returns (record dict, gallery image (BGR) or None, note). With
    `record_html`, the run is recorded in Meshcat and written there as one static HTML file."""
    from drake_grasp.visuomotor.trial import NETWORK_METHODS, RETRY_TIME_STEP, build_visuomotor_diagram, simulate_trial

    vspec, note = trial_spec(run_dir, campaign, identity, spec)
    if vspec.method in NETWORK_METHODS:  # as the campaign's workers ran (one torch thread each)
        import torch

        torch.set_num_threads(1)
    meshcat = None
    if record_html:
        from pydrake.geometry import Meshcat, MeshcatParams

        meshcat = Meshcat(MeshcatParams(host="localhost"))
    last = {}
    system = build_visuomotor_diagram(vspec, meshcat=meshcat, observe=lambda obs: last.update(obs=obs),
                                      time_step=RETRY_TIME_STEP if stored.get("physics_retry") else None)
    vis = system.station.visualizer
    if vis is not None:
        vis.StartRecording()
    run = simulate_trial(system)
    if vis is not None:
        vis.StopRecording()
        vis.PublishRecording()
        Path(record_html).parent.mkdir(parents=True, exist_ok=True)
        Path(record_html).write_text(meshcat.StaticHtml())
    record = run.record.to_dict()
    return record, trial_image(last.get("obs"), run.stop, record), note


# ---- the gallery image ---------------------------------------------------------------------------
VERMILLION, BLUISH_GREEN, GREY = (0, 94, 213), (115, 158, 0), (170, 170, 170)  # BGR, Okabe-Ito


def trial_image(obs, stop, record: dict, size: int = 256) -> np.ndarray:
    """Two panels side by side: the last depth image the policy was given (near bright; the cross:
    the hand's axis, which the wrist camera looks along; the image is in the camera's frame, turned
    with the hand), and the scene in the world frame from above (10 cm each way
    of the hand) where the approach ended: the true grasps (grey ticks along their closing axis,
    the closest green) and the hand's jaws (vermillion) with their closing axis."""
    import cv2

    left = np.full((size, size, 3), 235, np.uint8)
    if obs is not None:
        d = np.asarray(obs.depth, float)
        finite = np.isfinite(d) & (d > 0)  # no return: drawn as far
        if finite.any():
            lo, hi = np.percentile(d[finite], [2, 98])
            g = np.clip((hi - np.where(finite, d, hi)) / max(hi - lo, 1e-6), 0, 1)
            left = cv2.applyColorMap((g * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)
            left = cv2.resize(left, (size, size), interpolation=cv2.INTER_NEAREST)
        c = size // 2
        cv2.line(left, (c - 12, c), (c + 12, c), (255, 255, 255), 1, cv2.LINE_AA)
        cv2.line(left, (c, c - 12), (c, c + 12), (255, 255, 255), 1, cv2.LINE_AA)
        cv2.putText(left, f"last depth image, iteration {obs.iteration}", (6, size - 8), cv2.FONT_HERSHEY_SIMPLEX,
                    0.4, (255, 255, 255), 1, cv2.LINE_AA)
    else:
        cv2.putText(left, "no depth image", (60, size // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (60, 60, 60), 1, cv2.LINE_AA)
    right = np.full((size, size, 3), 255, np.uint8)
    if stop is not None:
        half = 0.10
        scale = size / (2 * half)
        hx, hy, ht = (float(v) for v in stop.hand[:3])

        def px(x, y):
            return (int(round(size / 2 + (x - hx) * scale)), int(round(size / 2 - (y - hy) * scale)))

        poses = np.asarray(stop.truth.poses)
        near = int(np.argmin(np.hypot(poses[:, 0] - hx, poses[:, 1] - hy))) if len(poses) else -1
        for i, (x, y, t) in enumerate(poses):
            if abs(x - hx) > half or abs(y - hy) > half:
                continue
            dx, dy = 0.006 * math.cos(t), 0.006 * math.sin(t)
            cv2.line(right, px(x - dx, y - dy), px(x + dx, y + dy), GREY, 1, cv2.LINE_AA)
        if near >= 0:
            x, y, t = poses[near]
            dx, dy = 0.012 * math.cos(t), 0.012 * math.sin(t)
            cv2.line(right, px(x - dx, y - dy), px(x + dx, y + dy), BLUISH_GREEN, 3, cv2.LINE_AA)
        ax, ay = math.cos(ht), math.sin(ht)  # the closing axis
        w, jaw = 0.04, 0.012  # drawn opening and jaw length (m)
        for sgn in (-1, 1):
            cx, cy = hx + sgn * w / 2 * ax, hy + sgn * w / 2 * ay
            cv2.line(right, px(cx + jaw * ay, cy - jaw * ax), px(cx - jaw * ay, cy + jaw * ax), VERMILLION, 3, cv2.LINE_AA)
        cv2.line(right, px(hx - w / 2 * ax, hy - w / 2 * ay), px(hx + w / 2 * ax, hy + w / 2 * ay), VERMILLION, 1,
                 cv2.LINE_AA)
        cv2.circle(right, px(hx, hy), 3, VERMILLION, -1, cv2.LINE_AA)
        dist = record.get("final_distance_m")
        cv2.putText(right, "from above, 20 x 20 cm, at the stop", (6, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1,
                    cv2.LINE_AA)
        if dist is not None:
            cv2.putText(right, f"to closest true grasp: {100 * dist:.1f} cm", (6, size - 8), cv2.FONT_HERSHEY_SIMPLEX,
                        0.4, (0, 0, 0), 1, cv2.LINE_AA)
    else:
        cv2.putText(right, "the approach did not end", (40, size // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (60, 60, 60), 1,
                    cv2.LINE_AA)
    img = np.concatenate([left, np.full((size, 4, 3), 255, np.uint8), right], axis=1)
    return img


# ---- the page ------------------------------------------------------------------------------------
def _outcome_text(r: dict) -> str:
    return "success" if r.get("success") else f"failed: {failure_kind(r) or r.get('failure')}"


def _pick(failed: list[dict], n: int) -> list[dict]:
    """n failed trials spread over the failure kinds (one of each in turn) and over the campaigns
    (each pick from the kind's campaign picked least so far), in key order within a campaign."""
    by_kind = {}
    for r in failed:
        by_kind.setdefault(failure_kind(r), {}).setdefault(_campaign_of(r), []).append(r)
    used, out = {}, []
    while len(out) < n and any(q for camps in by_kind.values() for q in camps.values()):
        for kind in sorted(by_kind):
            camps = {c: q for c, q in by_kind[kind].items() if q}
            if not camps or len(out) >= n:
                continue
            c = min(camps, key=lambda c: used.get(c, 0))
            used[c] = used.get(c, 0) + 1
            out.append(camps[c].pop(0))
    return out


def build(run_dir, out, replays: int = 3, gallery: int = 24, compare=None, log=None) -> dict:
    """Writes the page `out` (and its replays into `rp.replay_folder(out)`); returns what was
    written: bytes, seconds, the re-simulations and whether each matched the stored outcome."""
    t0 = time.perf_counter()
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    run_dir, out = Path(run_dir), Path(out)
    store = rp.open_store(run_dir)
    try:
        runs, configs, rows = load(store)
        created = rp.campaign_created(store)
    finally:
        store.close()
    if not runs:
        raise rp.ReportError(f"{run_dir}: no visuomotor campaigns in results.sqlite")
    other = None
    if compare is not None:
        other = rp.outcomes_to_compare(compare, run_dir, "visuomotor", "visuomotor results folder", outcomes)
    ordered = sorted(runs, key=lambda k: (SCENARIO_ORDER.index(k[0]), METHOD_ORDER.index(k[1]), k[2]))
    records = [r for k in ordered for r in runs[k]]
    specs = {json.loads(rec)["key"]: json.loads(spec) for c in rows for _, spec, rec, _ in rows[c]}
    table_rows = success_rows(runs)
    n_fail = sum(1 for r in records if not r.get("success"))

    page = rp.Page(f"Visuomotor campaigns: {run_dir}",
                   f"{len(runs)} campaigns, {len(records)} trials (scenarios x methods x motion noise); every outcome "
                   "judged by the physics simulation")
    cards = []
    cell = {(r["scenario"], r["method"], r["motion_noise"]): r for r in table_rows}
    for sc in SCENARIO_ORDER:
        r = cell.get((sc, "ctr", False))
        if r is not None and r["success_rate"] is not None:
            cards.append((f"CTR, {sc}", f"{100 * r['success_rate']:.1f} %",
                          f"[{100 * r['ci95_low']:.1f}, {100 * r['ci95_high']:.1f}] of {r['trials']}; source "
                          f"{SOURCE[sc][0]} % (UR5)"))
    cards.append(("failed trials", f"{n_fail} of {len(records)}", "all campaigns"))
    page.top = rp.headline(cards)
    page.add("tables", "Success beside the source",
             '<p class="muted">As <code>drake-grasp plot</code> writes them (comparison.md, success.md; Wilson 95 % '
             "intervals).</p><h3>Methods side by side</h3>" + rp.markdown_html(_comparison(table_rows, configs))
             + "<h3>Every campaign</h3><div class='wide'>" + rp.markdown_html(success_markdown(table_rows)) + "</div>")
    with tempfile.TemporaryDirectory() as tmp:
        figs = figures(runs, tmp)
        have_svg = all((run_dir / (Path(f).stem + ".svg")).exists() for f in figs)
        note = ("SVG copies beside the store's PNGs: " + ", ".join(f"<code>{Path(f).stem}.svg</code>" for f in figs)
                if have_svg else "(run <code>drake-grasp plot</code> for the PNG and SVG files)")
        page.add("figures", "Figures", "".join(rp.figure(f, Path(f).stem) for f in figs) + f"<p class='muted'>{note}</p>")

    for r in records:
        r["_noise"] = "yes" if r.get("motion_noise") else "no"
        r["_kind"] = failure_kind(r) or ""
        r["_final_cm"] = None if r.get("final_distance_m") is None else 100 * r["final_distance_m"]
        r["_init_cm"] = None if r.get("init_distance_m") is None else 100 * r["init_distance_m"]
    columns = [rp.Column("key", "key"), rp.Column("scenario", "scenario", facet=True),
               rp.Column("method", "method", facet=True), rp.Column("_noise", "motion noise", facet=True),
               rp.Column("trial", "trial", "num", 0), rp.Column("success", "outcome", "outcome"),
               rp.Column("_kind", "failure", facet=True), rp.Column("_init_cm", "start distance (cm)", "num", 1),
               rp.Column("_final_cm", "final distance (cm)", "num", 1), rp.Column("iterations_run", "iterations", "num", 0),
               rp.Column("stop", "stop", facet=True), rp.Column("held", "held"),
               rp.Column("sim_s", "sim time (s)", "num", 1), rp.Column("wall_s", "wall time (s)", "num", 1),
               rp.Column("seed", "seed", "num", 0)]
    page.add("trials", "Trials", rp.trials_table(columns, records))

    # gallery and replays: failures spread over kinds and campaigns, and a few successes
    failed = [r for r in records if not r.get("success") and failure_kind(r) != "error"]
    n_ok = min(SUCCESS_SAMPLES, max(gallery // 4, 1)) if gallery else 0
    picked = _pick(failed, max(gallery - n_ok, replays))
    ok_samples = []
    for sc in SCENARIO_ORDER:
        cands = [r for r in records if r.get("success") and r["scenario"] == sc]
        ctr = [r for r in cands if r["method"] == "ctr"]
        if (ctr or cands) and len(ok_samples) < n_ok:
            ok_samples.append((ctr or cands)[0])
    replay_keys = {r["key"] for r in picked[:replays]}
    folder = rp.replay_folder(out)
    groups, resims = {}, []
    work = picked + ok_samples
    for n, r in enumerate(work):
        key, camp = r["key"], _campaign_of(r)
        kind = failure_kind(r) or "success (sample)"
        html_out = folder / f"{key.replace('/', '_')}.html" if key in replay_keys else None
        log(f"report: re-simulating {key}{' (replay)' if html_out else ''} [{n + 1}/{len(work)}]")
        t1 = time.perf_counter()
        card = rp.Card(key, None, f"{r['scenario']}, {r['method']}, noise {r['_noise']}: {_outcome_text(r)}",
                       ok=bool(r.get("success")))
        try:
            again, img, note = resimulate(run_dir, camp, configs[(r["scenario"], r["method"], r["motion_noise"])],
                                          specs[key], r, html_out)
        except Exception as e:  # noqa: BLE001  (one trial that cannot be rerun is said on its card)
            card.note = f"re-simulation failed: {type(e).__name__}: {e}"[:300]
            resims.append({"key": key, "same_outcome": False, "replay": None, "error": card.note,
                           "seconds": round(time.perf_counter() - t1, 1)})
            groups.setdefault(kind, []).append(card)
            continue
        same = bool(again.get("success")) == bool(r.get("success"))
        resims.append({"key": key, "same_outcome": same, "replay": str(html_out) if html_out else None,
                       "seconds": round(time.perf_counter() - t1, 1)})
        card.image = rp.image_uri(img, max_width=516)
        card.note = ("re-simulated: same outcome" if same else f"re-simulated: DIFFERENT outcome ({_outcome_text(again)})") \
            + (f"; {note}" if note else "")
        if html_out is not None:
            card.links.append(("Meshcat replay", f"{folder.name}/{html_out.name}"))
        groups.setdefault(kind, []).append(card)
    drawn = {r["key"] for r in work}
    more = {}
    for r in failed:
        if r["key"] not in drawn:
            more.setdefault(failure_kind(r), []).append(r["key"])
    groups = {k: groups[k] for k in sorted(groups, key=lambda k: (k.startswith("success"), k))}
    for k in more:
        groups.setdefault(k, [])
    errors = [r["key"] for r in records if failure_kind(r) == "error"]
    page.add("gallery", "Failure gallery",
             "<p class='muted'>Failed trials grouped by what their record shows happened (record.failure_kind), and a "
             "success per scenario. Each is re-simulated from its stored spec and seed under the campaign's stored "
             "config and weights: left, the last depth image the controller was given (near bright); right, the scene "
             "from above where the approach ended, the true grasps as grey ticks along their closing axis (the "
             "closest green) and the hand's jaws in vermillion. At most --gallery "
             f"{gallery} are drawn; the others of each kind are listed (click a key to find it in the table)."
             + (f" Error trials (not outcomes): {len(errors)}." if errors else "") + "</p>"
             + rp.gallery(groups, more))
    if replay_keys:
        items = "".join(f"<li><a href='{folder.name}/{Path(x['replay']).name}'>{rp.esc(x['key'])}</a>: "
                        f"{'same outcome as stored' if x['same_outcome'] else 'DIFFERENT outcome from the stored one'}</li>"
                        for x in resims if x.get("replay"))
        page.add("replays", "Replays", "<p>Meshcat recordings of failed trials re-simulated from their stored seeds "
                 f"(files in <code>{rp.esc(folder.name)}/</code> beside this page; open one and press play in its "
                 f"Animation panel).</p><ul>{items}</ul>")
    if other is not None:
        mine = {c: {r["key"]: bool(r["success"]) for r in (json.loads(x[2]) for x in rows[c])
                    if not str(r.get("failure", "")).startswith("error")} for c in rows}
        page.add("compare", "Compared with another run",
                 rp.compare_html(rp.compare_outcomes(mine, other), str(run_dir), str(compare)))

    # provenance: what every campaign shares, then what differs
    camps = list(rows)
    flat = {c: rp.flatten(configs[tuple(_key(c))]) for c in camps}
    shared_keys = [k for k in flat[camps[0]] if all(flat[c].get(k) == flat[camps[0]][k] for c in camps)]
    shared = {k: flat[camps[0]][k] for k in shared_keys}
    differing = sorted({k for c in camps for k in flat[c]} - set(shared_keys))
    weights_now = {}
    from drake_grasp.visuomotor.trial import stored_campaign_weights

    for c in camps:
        try:
            w = stored_campaign_weights(run_dir, c)
            weights_now[c] = "—" if w is None else ", ".join(Path(p).name for p in w)
        except ValueError:
            weights_now[c] = "not in models/"
    camp_rows = []
    for c in camps:
        first, last = rp.finished_range(rows[c])
        camp_rows.append([c, len(rows[c]), rp.created(created.get(c)), f"{rp.created(first)} to {rp.created(last)}",
                          *[json.dumps(flat[c].get(k)) for k in differing], weights_now[c]])
    cmd = ("drake-grasp experiment visuomotor --scenario S --method M [--motion-noise] --trials N --out "
           f"{run_dir} (the store keeps no command line; each campaign's scenario, method and noise are its name, "
           "its settings the stored config; `python -m drake_grasp.visuomotor.protocol` runs them all)")
    page.add("provenance", "Configuration and provenance",
             f"<p>Store <code>{rp.esc(run_dir / 'results.sqlite')}</code>. Command: {rp.esc(cmd)}</p>"
             "<h3>Every campaign</h3><div class='wide'>"
             + rp.table(["campaign", "trials", "registered", "trials finished", *differing, "weights in models/ now"],
                        camp_rows) + "</div>"
             "<h3>Settings every campaign shares (stored config)</h3>" + rp.kv_table(shared)
             + "<h3>This page was generated with</h3>" + rp.kv_table(rp.generator_provenance()))
    size = page.write(out)
    for r in records:
        for k in ("_noise", "_kind", "_final_cm", "_init_cm"):
            r.pop(k, None)
    return {"out": str(out), "bytes": size, "seconds": round(time.perf_counter() - t0, 1), "resimulated": resims,
            "replays": [x["replay"] for x in resims if x.get("replay")], "system": "visuomotor"}


def _key(campaign: str) -> tuple:
    _, scenario, method, noise = campaign.split("/")
    return scenario, method, noise == "noise"
