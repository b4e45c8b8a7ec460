"""The report page of a Niryo campaign folder (`drake-grasp report RUN_DIR`): provenance, tables
1-3 beside the source (tables/report.md as `drake-grasp plot` writes it), figures 15-18, the
trials table, the gallery (each trial's detection image with its chosen grasp, grouped by failure
reason) and Meshcat replays of failed trials.

Images come from RUN_DIR/images/ (a campaign run with --images); a trial without one is
re-simulated from its stored spec and seed (`run_niryo_trial(spec, image_out=...)`), at most
`gallery` of them. A replay is such a re-simulation with a Meshcat recording; every re-simulation's
outcome is set beside the stored one on its card.

Re-simulations run the GR-ConvNet weights the campaign ran with, found by the SHA-256 its config
stores (`campaign_weights`: the file given with --weights, else a file in models/ with that
SHA-256); where none has it, nothing is re-simulated and the page says why.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

from drake_grasp.core import report_page as rp
from drake_grasp.niryo.report import SOURCE, figures, markdown, summaries_of

CAMPAIGN = "niryo"
NO_IMAGE = {"marker_not_found": "no detection image: the marker was not found, so detection did not run"}


def _file_key(key: str) -> str:
    return key.replace("/", "_")


def _outcome(rec: dict) -> tuple:
    return bool(rec.get("success")), bool(rec.get("completed")), rec.get("failure")


def _outcome_text(o: tuple) -> str:
    return ("success" if o[0] else "failed") + (", completed" if o[1] else "") + (f", {o[2]}" if o[2] else "")


def resimulate(spec: dict, image_out=None, record_html=None, trial: dict | None = None, weights=None) -> dict:
    """A stored trial run again from its spec and seed with its campaign's trial config (`trial`:
    the config's "trial", TrialConfig.from_config) and GR-ConvNet `weights` (default: the shipped
    ones); the record; the image and the replay written where asked."""
    from drake_grasp.niryo.trial import TrialConfig, TrialSpec, default_model, run_niryo_trial

    spec = TrialSpec(**spec)
    model = default_model(weights=weights) if spec.detector == "grconvnet" else None
    return run_niryo_trial(spec, model=model, image_out=image_out, record_html=record_html,
                           config=TrialConfig.from_config(trial)).to_dict()


def campaign_weights(config: dict, weights=None) -> tuple[str | None, str]:
    """The GR-ConvNet weights file a campaign ran with, and a line saying how it was found.
    `weights` (the report's --weights) must have the SHA-256 the config stores (ReportError naming
    both otherwise); without it, the file in models/ with that SHA-256
    (core.weights.models_by_sha256, as a visuomotor page finds its networks). (None, why) when no
    file has it; a config that stores none (a store written before the hash was kept) gets
    `weights` or the shipped file, said so."""
    from drake_grasp.core.weights import models_by_sha256, weights_sha256
    from drake_grasp.niryo.detector import DEFAULT_WEIGHTS

    stored = config.get("grconvnet_sha256")
    if weights is not None:
        path = Path(weights)
        if not path.is_file():
            raise rp.ReportError(f"--weights {weights}: no such file")
        sha = weights_sha256(path)
        if stored is not None and sha != stored:
            raise rp.ReportError(f"--weights {weights}: SHA-256 {sha}, but the campaign ran with weights of SHA-256 "
                                 f"{stored}")
        return str(path), f"{path} (--weights" + (", its SHA-256 the stored one)" if stored else "; no SHA-256 stored)")
    if stored is None:
        return str(DEFAULT_WEIGHTS), f"{DEFAULT_WEIGHTS} (the shipped file: the store keeps no SHA-256 to check)"
    path = models_by_sha256().get(stored)
    if path is not None:
        return str(path), f"models/{path.name} (found by the stored SHA-256)"
    return None, (f"none: no file in models/ has the stored SHA-256 {stored}, so no trial was re-simulated "
                  f"(pass the campaign's weights with --weights FILE)")


def outcomes(store) -> dict[str, dict[str, bool]]:
    """{campaign: {key: success}} without error trials (the compare section's input)."""
    return {c: {r["key"]: bool(r["success"]) for r in store.records(c)
                if not str(r.get("failure") or "").startswith("error")} for c in store.campaigns()}


def _command(config: dict, run_dir, weights=None) -> str:
    """The `experiment niryo` command of a stored config (`weights`: the campaign's file where it
    is not the shipped one)."""
    parts = ["drake-grasp experiment niryo"]
    for flag, key in (("--objects", "objects"), ("--poses", "poses"), ("--gdps", "gdps"), ("--trials", "trials"),
                      ("--approach", "approach"), ("--seed", "seed")):
        if key in config:
            v = config[key]
            parts.append(f"{flag} {' '.join(map(str, v)) if isinstance(v, list) else v}")
    from drake_grasp.niryo.heights import DEFAULT_GRASP_HEIGHT
    from drake_grasp.niryo.rectangles import DEFAULT_RANKING
    from drake_grasp.niryo.trial import TrialConfig

    trial = TrialConfig.from_config(config.get("trial"))
    if trial.view.fit_object:
        parts.append("--view fit")
    if trial.ranking != DEFAULT_RANKING:  # a campaign stored before the ranking existed: by quality
        parts.append(f"--ranking {trial.ranking}")
    if trial.grasp_height != DEFAULT_GRASP_HEIGHT:  # one stored before the grasp height: "top"
        parts.append(f"--grasp-height {trial.grasp_height}")
    from drake_grasp.niryo.detector import DEFAULT_WEIGHTS

    if weights is not None and Path(weights).resolve() != Path(DEFAULT_WEIGHTS).resolve():
        parts.append(f"--weights {weights}")
    return " ".join(parts + [f"--out {run_dir}"])


def build(run_dir, out, replays: int = 3, gallery: int = 24, compare=None, log=None, weights=None) -> dict:
    """Writes the page `out` (and its replays into `rp.replay_folder(out)`); returns what was
    written: bytes, seconds, re-simulations and whether each matched the stored outcome. `weights`:
    the GR-ConvNet file the campaign ran with, when models/ has none of its SHA-256
    (campaign_weights); checked before any work."""
    t0 = time.perf_counter()
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    run_dir, out = Path(run_dir), Path(out)
    store = rp.open_store(run_dir)
    try:
        if CAMPAIGN not in store.campaigns():
            raise rp.ReportError(f"{run_dir}: no Niryo campaign in results.sqlite")
        config = store.config(CAMPAIGN) or {}
        rows = store.rows(CAMPAIGN)
        created = rp.campaign_created(store).get(CAMPAIGN)
    finally:
        store.close()
    if not rows:
        raise rp.ReportError(f"{run_dir}: the Niryo campaign has no finished trials yet")
    resim_weights, weights_note = campaign_weights(config, weights)
    if resim_weights is None:  # nothing to re-simulate with: stored images only, the page says why
        replays, gallery = 0, 0
    other = None
    if compare is not None:
        other = rp.outcomes_to_compare(compare, run_dir, "niryo", "Niryo campaign folder", outcomes)
    specs = {k: json.loads(s) for k, s, _, _ in rows}
    records = [json.loads(r) for _, _, r, _ in rows]
    by_key = {r["key"]: r for r in records}
    summaries = summaries_of(records)
    t = summaries["all"]

    page = rp.Page(f"Niryo GR-ConvNet campaign: {run_dir}",
                   f"{t['trials']} trials ({', '.join(config.get('objects', []))}; {config.get('poses', '?')} poses; "
                   f"GDPs {', '.join(config.get('gdps', []))}; {config.get('trials', '?')} trials each), seed "
                   f"{config.get('seed', '?')}; every outcome judged by the physics simulation")
    cards = []
    for name in ("perpendicular", "lateral"):
        if name in summaries:
            s = summaries[name]
            lo, hi = s["mean_gsr_ci95"]
            cards.append((f"GSR, {name} GDP", f"{s['mean_gsr']:.1f} %",
                          f"95 % CI [{lo:.1f}, {hi:.1f}]; source {SOURCE[name]['gsr']:.0f} % (real robot)"))
    cards.append(("failures", f"{sum(t['failures'].values())} of {t['trials']}",
                  ", ".join(f"{k} {v}" for k, v in t["failures"].items()) or "none"))
    inf = t["inference_ms"]
    if inf["mean"] is not None:
        cards.append(("inference", f"{inf['mean'] / 1000:.3f} s", f"mean; source {SOURCE['inference_s']} s (Jetson Nano)"))
    page.top = rp.headline(cards)

    # provenance
    first, last = rp.finished_range(rows)
    from drake_grasp.core.weights import weights_sha256
    from drake_grasp.niryo.detector import DEFAULT_WEIGHTS

    try:
        now_sha = weights_sha256(DEFAULT_WEIGHTS)
    except Exception as e:  # noqa: BLE001  (a missing weights file is said, not fatal: the page reads the store)
        now_sha = f"unreadable ({e})"
    stored_sha = config.get("grconvnet_sha256")
    prov = {"campaign": CAMPAIGN, "store": str(run_dir / "results.sqlite"), "registered": rp.created(created),
            "trials finished": f"{rp.created(first)} to {rp.created(last)}",
            "command (rebuilt from the stored config; the store keeps no command line)": _command(config, run_dir, resim_weights),
            "GR-ConvNet weights SHA-256 (stored)": stored_sha or "not stored",
            f"GR-ConvNet weights SHA-256 of the shipped file ({Path(DEFAULT_WEIGHTS).name})":
                now_sha + ("" if stored_sha is None or now_sha == stored_sha else "  (not the campaign's)"),
            "weights the re-simulations below ran": weights_note,
            "code versions": "not stored by the Niryo campaign (the generator's are below)"}
    page.add("tables", "Tables 1-3 beside the source",
             '<p class="muted">As <code>drake-grasp plot</code> writes them to tables/report.md (Wilson 95 % intervals).</p>'
             + rp.markdown_html(markdown(summaries)))
    with tempfile.TemporaryDirectory() as tmp:
        figs = figures(summaries, tmp)
        svg_note = ("SVG: " + ", ".join(f"<code>plots/{Path(f).stem}.svg</code>" for f in figs)
                    if all((run_dir / "plots" / (Path(f).stem + ".svg")).exists() for f in figs) else
                    "(run <code>drake-grasp plot</code> for the PNG and SVG files)")
        page.add("figures", "Figures 15-18", "".join(rp.figure(f, Path(f).stem.replace("_", ", "), "") for f in figs)
                 + f"<p class='muted'>{svg_note}</p>")

    columns = [rp.Column("key", "key"), rp.Column("object", "object", facet=True), rp.Column("pose", "pose", facet=True),
               rp.Column("gdp", "GDP", facet=True), rp.Column("trial", "trial", "num", 0),
               rp.Column("success", "grasp", "outcome"), rp.Column("completed", "completed", facet=True),
               rp.Column("failure", "failure", facet=True), rp.Column("grasps_detected", "grasps", "num", 0),
               rp.Column("inference_ms", "inference (ms)", "num", 1),
               rp.Column("pose_generation_ms", "pose generation (ms)", "num", 1),
               rp.Column("sim_time_s", "sim time (s)", "num", 2), rp.Column("wall_time_s", "wall time (s)", "num", 2),
               rp.Column("seed", "seed", "num", 0)]
    page.add("trials", "Trials", rp.trials_table(columns, records))

    # gallery and replays
    failed = sorted((r for r in records if r.get("failure")), key=lambda r: (r["failure"], r["key"]))
    kinds = {}
    for r in failed:
        kinds.setdefault(r["failure"], []).append(r)
    replay_keys = []  # round robin over the failure reasons, in key order within each
    queues = [list(v) for v in kinds.values()]
    while len(replay_keys) < replays and any(queues):
        for q in queues:
            if q and len(replay_keys) < replays:
                replay_keys.append(q.pop(0)["key"])
    successes = {}
    for r in records:
        if r.get("success") and not r.get("failure"):
            successes.setdefault(r["object"], r)
    folder = rp.replay_folder(out)
    resims, budget = [], gallery
    groups, more = {}, {}
    images_dir = run_dir / "images"
    work = [(r["failure"], r) for r in failed] + [("success (one per object)", r) for r in successes.values()]
    with tempfile.TemporaryDirectory() as tmp:
        for n, (kind, r) in enumerate(work):
            key = r["key"]
            png = images_dir / f"{_file_key(key)}.png"
            want_replay = key in replay_keys
            card = rp.Card(key, None, f"{r['object']} / {r['pose']} / {r['gdp']}: "
                                      f"{_outcome_text(_outcome(r))}", ok=bool(r.get("success")) and not r.get("failure"))
            has_image = png.is_file()
            needs_run = want_replay or (not has_image and kind not in NO_IMAGE and budget > 0)
            if not has_image and not needs_run and kind not in NO_IMAGE:
                more.setdefault(kind, []).append(key)
                continue
            if needs_run:
                image_out = None if has_image else Path(tmp) / f"{_file_key(key)}.png"
                html_out = folder / f"{_file_key(key)}.html" if want_replay else None
                if html_out is not None:
                    folder.mkdir(exist_ok=True)
                log(f"report: re-simulating {key} ({'replay' if want_replay else 'image'}) [{n + 1}/{len(work)}]")
                t1 = time.perf_counter()
                again = resimulate(specs[key], image_out=image_out, record_html=html_out, trial=config.get("trial"),
                                   weights=resim_weights)
                same = _outcome(again) == _outcome(r)
                resims.append({"key": key, "same_outcome": same, "replay": str(html_out) if html_out else None,
                               "seconds": round(time.perf_counter() - t1, 1)})
                if not want_replay:
                    budget -= 1
                card.note = ("re-simulated from the stored seed: same outcome" if same else
                             f"re-simulated from the stored seed: DIFFERENT outcome ({_outcome_text(_outcome(again))})")
                if html_out is not None:
                    card.links.append(("Meshcat replay", f"{folder.name}/{html_out.name}"))
                if image_out is not None and image_out.is_file():
                    png = image_out
            if png.is_file():
                import cv2

                card.image = rp.image_uri(cv2.imread(str(png)))
            else:
                card.note = NO_IMAGE.get(kind, card.note or "no detection image")
            groups.setdefault(kind, []).append(card)
    note = (f"<p class='muted'>Each failed trial (failure reason: grasp missed, slipped on the lift, dropped in the "
            f"stability sweep, marker not found, ...) and one success per object: the detection image with the chosen "
            f"grasp drawn (its rectangle: jaw edges green, opening edges red). Images from <code>{images_dir}</code> where the campaign "
            f"saved them (--images), else re-simulated from the stored spec and seed (at most --gallery {gallery}). "
            f"Click a key to find the trial in the table.</p>")
    if resim_weights is None:
        note += f"<p class='muted'>Re-simulations: {rp.esc(weights_note)}.</p>"
    page.add("gallery", "Failure gallery", note + rp.gallery(groups, more))
    if replay_keys:
        items = "".join(f"<li><a href='{folder.name}/{_file_key(k)}.html'>{rp.esc(k)}</a>: stored "
                        f"{rp.esc(_outcome_text(_outcome(by_key[k])))}; replay "
                        f"{'same outcome' if next(x for x in resims if x['key'] == k)['same_outcome'] else 'DIFFERENT outcome'}"
                        "</li>" for k in replay_keys)
        page.add("replays", "Replays", f"<p>Meshcat recordings of failed trials, re-simulated from their stored seed "
                 f"(files in <code>{rp.esc(folder.name)}/</code> beside this page; open one in a browser and press "
                 f"play in its Animation panel).</p><ul>{items}</ul>")
    if other is not None:
        mine = {CAMPAIGN: {r["key"]: bool(r["success"]) for r in records
                           if not str(r.get("failure") or "").startswith("error")}}
        page.add("compare", "Compared with another run", rp.compare_html(rp.compare_outcomes(mine, other),
                                                                         str(run_dir), str(compare)))
    provenance = ("<h3>The campaign</h3>" + rp.kv_table(prov) + "<h3>Stored configuration</h3>" + rp.kv_table(config)
                  + "<h3>This page was generated with</h3>" + rp.kv_table(rp.generator_provenance()))
    page.add("provenance", "Configuration and provenance", provenance)
    size = page.write(out)
    return {"out": str(out), "bytes": size, "seconds": round(time.perf_counter() - t0, 1), "resimulated": resims,
            "replays": [r["replay"] for r in resims if r["replay"]], "system": "niryo"}
