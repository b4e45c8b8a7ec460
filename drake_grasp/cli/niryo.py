"""The Niryo GR-ConvNet system's commands: pick, demo, experiment niryo, calibrate, capture,
detect, dataset / train / eval grconvnet, and its plots. Argument parsing and printing only: the work
is done by drake_grasp.niryo.

Each command imports the package modules it runs inside its function: pydrake and torch cost seconds
to import, and `--help` or an unrelated command should not pay for them."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from drake_grasp.cli.common import (
    UsageError,
    _emit,
    add_budget_args,
    add_executor_args,
    checked_workers,
    executor_choice,
    count,
    fraction,
    output_folder,
    positive,
    seed,
    time_step,
    training_command,
    training_out,
    writable_file,
)
from drake_grasp.cli.common import fmt as _fmt
from drake_grasp.core.objects import CATALOGUE
from drake_grasp.core.paths import DEFAULT_GRCONVNET
from drake_grasp.niryo.heights import DEFAULT_GRASP_HEIGHT, GRASP_HEIGHTS
from drake_grasp.niryo.rectangles import DEFAULT_RANKING, RANKINGS

PICK_JITTER_M = 0.003
PICK_JITTER_DEG = 3.0
GDPS = ["perpendicular", "right", "left"]


def _pick_one(name, pose, seed, args, meshcat=None, record=None, scenario=None):
    from drake_grasp.niryo.pick import run_pick
    from drake_grasp.core.scenario import scenario_for_object

    if scenario is None:
        scenario = scenario_for_object(name, pose, seed, jitter_m=PICK_JITTER_M, jitter_deg=PICK_JITTER_DEG)
    if args.time_step:
        scenario.plant.time_step = args.time_step
    scenario.camera.enabled = False  # the scripted pick uses no image: skip the renderer
    return run_pick(name, pose, seed, scenario=scenario, meshcat=meshcat, record_html=record)


def cmd_pick(args) -> int:
    from drake_grasp.core.scenario import ScenarioError, load_scenario

    scenario = None
    name = args.object
    if args.scenario:
        try:
            scenario = load_scenario(args.scenario)
        except ScenarioError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        if not scenario.objects:
            print(f"error: {args.scenario}: field objects: the scenario has no object to pick", file=sys.stderr)
            return 2
        name = name or scenario.objects[0].name
    if not name:
        print("error: --object NAME (or --scenario FILE) is required", file=sys.stderr)
        return 2
    from drake_grasp.cli.objects import resolve_objects
    from drake_grasp.core.objects import get_object

    name = resolve_objects([name], "--object")[0]  # a catalogue name, a library entry or a file
    try:
        get_object(name).rest_pose(args.pose)
    except ValueError as e:
        print(f"error: --pose: {e}", file=sys.stderr)
        return 2
    meshcat = None
    if args.meshcat:
        from pydrake.geometry import Meshcat, MeshcatParams

        meshcat = Meshcat(MeshcatParams(host="localhost"))
        print(f"meshcat: {meshcat.web_url()}", flush=True)
    record = Path(args.record) if args.record else None
    if record:
        record.parent.mkdir(parents=True, exist_ok=True)
        if meshcat is None:
            from pydrake.geometry import Meshcat, MeshcatParams

            meshcat = Meshcat(MeshcatParams(host="localhost"))
    rec = _pick_one(name, args.pose, args.seed, args, meshcat=meshcat, record=record, scenario=scenario)
    d = json.loads(rec.to_json())
    if not args.json:
        verdict = "completed" if rec.completed else ("grasped, dropped" if rec.success else f"failed ({rec.failure})")
        print(
            f"{rec.object} [{rec.pose}] seed {rec.seed}: {verdict}; "
            f"lifted {0 if rec.lift_height_m is None else rec.lift_height_m * 100:.1f} cm; "
            f"{rec.sim_time_s:.1f} s simulated in {rec.wall_time_s:.1f} s "
            f"({rec.sim_time_s / max(rec.wall_time_s, 1e-9):.1f}x real time)"
        )
        if record:
            print(f"replay: {record}")
    if args.meshcat and sys.stdin.isatty():
        input("Meshcat is still serving the replay; press Enter to exit. ")
    _emit(args, d)
    return 0


DEMO_OUTPUTS = ("results.sqlite", "images", "plots", "tables")


def _replace_demo_folder(out: Path, force: bool) -> None:
    """The demo rebuilds its folder: it replaces a previous demo's outputs there, and refuses (without
    --force) a folder that holds anything else, such as a campaign's results."""
    import shutil

    from drake_grasp.core.store import ResultsStore, StoreError

    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: is a file, not a folder")
    if not out.exists():
        return
    ours = [p for p in out.iterdir() if p.name in DEMO_OUTPUTS or (p.name.startswith("replay_") and p.suffix == ".html")]
    other = sorted(p.name for p in out.iterdir() if p not in ours and p.name != ".lock")
    not_demo = []
    db = out / "results.sqlite"
    if db.exists():
        try:
            st = ResultsStore(db, readonly=True)
            try:
                not_demo = [c for c in st.campaigns() if not (st.config(c) or {}).get("demo")]
            finally:
                st.close()
        except StoreError:
            not_demo = ["(an unreadable results.sqlite)"]
    if (other or not_demo) and not force:
        what = ", ".join([f"campaign {c}" for c in not_demo] + other)
        raise UsageError(f"--out {out}: holds {what}, not a previous demo's outputs; the demo replaces its "
                         "folder's results: choose another --out, or pass --force to replace them")
    if ours:
        print(f"demo: replacing the previous outputs in {out}/ ({', '.join(sorted(p.name for p in ours))})"
              + (f"; keeping {', '.join(other)}" if other else ""), flush=True)
    for p in ours:
        if p.is_dir():
            shutil.rmtree(p)
        else:
            p.unlink()


def cmd_demo(args) -> int:
    """The main job: one trial of the whole GR-ConvNet pipeline per object from the perpendicular GDP."""
    import dataclasses

    from drake_grasp.niryo.protocol import CAMPAIGN, niryo_specs, run_campaign
    from drake_grasp.niryo.metrics import summarise
    from drake_grasp.niryo.trial import run_niryo_trial
    from drake_grasp.core.store import ResultsStore
    from drake_grasp.niryo.report import make_report
    from drake_grasp.core.paths import DEFAULT_GRCONVNET

    if not DEFAULT_GRCONVNET.exists():
        print(f"error: {DEFAULT_GRCONVNET}: the GR-ConvNet weights are missing", file=sys.stderr)
        return 2
    from drake_grasp.cli.objects import resolve_objects

    args.objects = resolve_objects(args.objects, "--objects")
    out = Path(args.out)
    _replace_demo_folder(out, args.force)
    specs = niryo_specs(args.objects, 1, ["perpendicular"], 1, args.seed)
    args.workers = checked_workers(args.workers, len(specs))
    print(f"demo: {len(specs)} trials of the full pipeline (ArUco calibration, GR-ConvNet, IK, pick, "
          f"stability sweep, place) from the perpendicular GDP -> {out}/", flush=True)
    # The first trial runs here with a Meshcat recording (its replay) and goes into the store;
    # the campaign then runs the others, so no trial is simulated twice.
    from drake_grasp.niryo.trial import DEFAULT_TRIAL

    config = {"demo": True, "seed": args.seed}
    replay = out / f"replay_{specs[0].object}.html"
    first = run_niryo_trial(specs[0], image_out=out / "images" / f"{specs[0].key.replace('/', '_')}.png",
                            record_html=replay, config=DEFAULT_TRIAL)
    store = ResultsStore(out / "results.sqlite")
    # the config the campaign below registers (run_campaign adds the trials' variation to it)
    store.register(CAMPAIGN, {**config, "trial": DEFAULT_TRIAL.as_config()})
    store.add(CAMPAIGN, first.key, dataclasses.asdict(specs[0]), first.to_dict())
    store.close()
    records = run_campaign(specs, out, workers=args.workers, resume=True, config=config, images=True,
                           progress=not args.json)
    print(f"{'object':<10}{'pose':<10}{'success':<9}{'completed':<11}{'failure':<22}{'inference ms':>13}{'6-DOF ms':>10}")
    for r in sorted(records, key=lambda r: args.objects.index(r["object"])):
        f = lambda v: "-" if v is None else f"{v:.0f}"  # noqa: E731
        print(f"{r['object']:<10}{r['pose']:<10}{str(r['success']):<9}{str(r['completed']):<11}"
              f"{str(r['failure'] or '-'):<22}{f(r.get('inference_ms')):>13}{f(r.get('pose_generation_ms')):>10}")
    make_report(out)
    s = summarise(records)
    print(f"{s['successes']}/{s['trials']} grasped, {s['completed']}/{s['trials']} completed; results in "
          f"{out / 'results.sqlite'}, images in {out / 'images'}, plots in {out / 'plots'}, replay {replay}")
    _emit(args, {"trials": s["trials"], "successes": s["successes"], "completed": s["completed"],
                 "mean_gsr": s["mean_gsr"], "mean_cr": s["mean_cr"], "out": str(out), "replay": str(replay),
                 "records": records})
    return 0


def _trial_config(args):
    """The campaign's TrialConfig from the flags that set it (recorded in its config under "trial")."""
    import dataclasses

    from drake_grasp.niryo.trial import DEFAULT_TRIAL
    from drake_grasp.niryo.view import FIT_VIEW

    return dataclasses.replace(DEFAULT_TRIAL, view=FIT_VIEW if args.view == "fit" else DEFAULT_TRIAL.view,
                               ranking=args.ranking, grasp_height=args.grasp_height)


def cmd_experiment(args) -> int:
    from drake_grasp.niryo.protocol import niryo_specs, run_campaign
    from drake_grasp.niryo.metrics import by_gdp, summarise
    from drake_grasp.core.store import StoreError

    from drake_grasp.cli.objects import resolve_objects
    from drake_grasp.core.library import object_hashes
    from drake_grasp.niryo.detectors import DEFAULT_DETECTOR, detector_identity

    args.objects = resolve_objects(args.objects, "--objects")  # catalogue names, library entries, files
    detector = detector_identity(args.detector)  # UsageError-like DetectorError for an unknown one
    specs = niryo_specs(args.objects, args.poses, args.gdps, args.trials, args.seed, args.approach, args.detector)
    workers = checked_workers(args.workers, len(specs))
    if args.retry_errors and not args.resume:
        raise UsageError("--retry-errors needs --resume (it reruns stored trials)")
    from drake_grasp.core.errors import WeightsError
    from drake_grasp.core.weights import weights_sha256
    from drake_grasp.niryo.detector import DEFAULT_WEIGHTS
    from drake_grasp.niryo.grconvnet import load_model

    if args.view != "source" and args.detector != DEFAULT_DETECTOR:
        raise UsageError(f"--view {args.view}: GR-ConvNet's crop, but --detector is {args.detector}")
    if args.ranking != DEFAULT_RANKING and args.detector != DEFAULT_DETECTOR:
        raise UsageError(f"--ranking {args.ranking}: GR-ConvNet's decoder, but --detector is {args.detector}")
    if args.grasp_height != DEFAULT_GRASP_HEIGHT and args.detector != DEFAULT_DETECTOR:
        raise UsageError(f"--grasp-height {args.grasp_height}: GR-ConvNet's grasps (the only ones with surface points), "
                         f"but --detector is {args.detector}")
    if args.weights:  # absolute: a worker (or a Ray node) may run in another folder
        args.weights = str(Path(args.weights).resolve())
    weights = args.weights or str(DEFAULT_WEIGHTS)
    if args.weights:
        if args.detector != DEFAULT_DETECTOR:
            raise UsageError(f"--weights {args.weights}: GR-ConvNet's weights, but --detector is {args.detector}")
        try:
            load_model(weights)  # before any trial: a missing, corrupt or mismatched file is one line
        except WeightsError as e:
            raise UsageError(f"--weights: {e}") from None
    # what decides the outcomes beyond the specs: GR-ConvNet's weights (by content: other weights
    # are another campaign, and a resume with them is refused naming grconvnet_sha256); another
    # detector's campaign does not run them, so does not record them
    config = {"objects": args.objects, "poses": args.poses, "gdps": args.gdps, "trials": args.trials, "seed": args.seed,
              "approach": args.approach}
    if args.detector == DEFAULT_DETECTOR:
        config["grconvnet_sha256"] = weights_sha256(weights)
    # imported objects' content hashes and a non-default detector join the identity (the defaults'
    # config is unchanged, so stored GR-ConvNet campaigns of catalogue objects still resume)
    hashes = object_hashes(args.objects)
    if hashes:
        config["object_sha256"] = hashes
    if args.detector != DEFAULT_DETECTOR:
        config["detector"] = detector
    print(f"niryo protocol: {len(specs)} trials -> {args.out}/results.sqlite", flush=True)
    try:
        records = run_campaign(specs, args.out, workers=workers, resume=args.resume, config=config,
                               images=args.images, progress=True, retry_errors=args.retry_errors,
                               campaign=campaign_name(args.detector), weights=args.weights,
                               trial=_trial_config(args), **executor_choice(args))
    except StoreError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    per = by_gdp(records)
    total = summarise(records)
    for gdp, s in per.items():
        ci = s["pooled_cr_ci95"]
        print(f"{gdp:<14} {s['trials']:>4} trials  GSR {s['mean_gsr']:.1f} % [{s['mean_gsr_ci95'][0]:.1f}, "
              f"{s['mean_gsr_ci95'][1]:.1f}]  mean CR {_fmt(s['mean_cr'])} % (pooled {_fmt(s['pooled_cr'])} % "
              f"[{_fmt(ci[0])}, {_fmt(ci[1])}])  failures {s['failures']}")
    summary = {
        "trials": total["trials"], "mean_gsr": total["mean_gsr"], "mean_cr": total["mean_cr"],
        "mean_gsr_ci95": total["mean_gsr_ci95"], "pooled_cr": total["pooled_cr"],
        "pooled_cr_ci95": total["pooled_cr_ci95"],
        "inference_ms": total["inference_ms"], "pose_generation_ms": total["pose_generation_ms"],
        "gdps": {g: {"trials": s["trials"], "gsr": s["mean_gsr"], "gsr_ci95": s["mean_gsr_ci95"], "cr": s["mean_cr"],
                     "pooled_cr": s["pooled_cr"], "pooled_cr_ci95": s["pooled_cr_ci95"], "failures": s["failures"]}
                 for g, s in per.items()},
        "out": str(args.out),
    }
    _emit(args, summary)
    return 0


def campaign_name(detector: str) -> str:
    """The store's campaign of a detector: "niryo" for GR-ConvNet (as always), "niryo/NAME" else, so
    both share one folder and `drake-grasp plot` sets them side by side."""
    from drake_grasp.niryo.detectors import DEFAULT_DETECTOR
    from drake_grasp.niryo.protocol import CAMPAIGN

    return CAMPAIGN if detector == DEFAULT_DETECTOR else f"{CAMPAIGN}/{detector}"


def cmd_plot(args) -> int:
    from drake_grasp.niryo.detector_report import detector_table
    from drake_grasp.niryo.report import make_report

    try:
        rep = make_report(args.run_dir)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    side = detector_table(args.run_dir)
    if side:
        rep["detectors"] = side
        print(f"detectors side by side ({', '.join(side['detectors'])}): {side['table']}")
    print(f"wrote {len(rep['plots'])} plots and the tables in {rep['tables']}")
    _emit(args, {"plots": rep["plots"], "tables": rep["tables"]})
    return 0


def _perception_scenario(args):
    from drake_grasp.core.scenario import ScenarioError, load_scenario, scenario_for_object

    if args.scenario:
        try:
            scenario = load_scenario(args.scenario)
        except ScenarioError as e:
            print(f"error: {e}", file=sys.stderr)
            return None
    else:
        from drake_grasp.cli.objects import resolve_objects

        scenario = scenario_for_object(resolve_objects([args.object], "--object")[0], args.pose, args.seed)
    scenario.camera.enabled = True
    scenario.camera.depth_noise = not args.no_noise
    scenario.seed = args.seed
    return scenario


def cmd_calibrate(args) -> int:
    from drake_grasp.niryo.gdp import calibrate_gdp

    scenario = _perception_scenario(args)
    if scenario is None:
        return 2
    gdps = ["right", "perpendicular", "left"] if args.gdp == "all" else [args.gdp]
    rows = []
    for gdp in gdps:
        capture, result, err = calibrate_gdp(gdp, scenario, use_depth=not args.no_depth)
        row = {"gdp": gdp, **err, "method": result.method, "marker_ids": result.marker_ids,
               "reason": result.reason, "reprojection_px": result.reprojection_px,
               "depth_noise": scenario.camera.depth_noise}
        rows.append(row)
        if result.found:
            print(f"{gdp:<14} found markers {result.marker_ids} by {result.method}: "
                  f"translation {err['translation_error_mm']:.2f} mm, rotation {err['rotation_error_deg']:.3f} deg, "
                  f"workspace centre {err['centre_error_px']:.2f} px", flush=True)
        else:
            print(f"{gdp:<14} not found: {result.reason}", flush=True)
    _emit(args, rows[0] if len(rows) == 1 else {"gdps": rows})
    return 0 if all(r["found"] for r in rows) else 1


def cmd_capture(args) -> int:
    import numpy as np

    from drake_grasp.niryo.aruco import calibrate, marker_specs
    from drake_grasp.niryo.bundle import write_bundle
    from drake_grasp.niryo.gdp import calibration_errors, capture_at_gdp

    out = output_folder(args.out)  # before the simulation
    held = [n for n in ("rgb.png", "depth.npy", "calibration.json") if (out / n).exists()]
    if held and not args.force:
        raise UsageError(f"--out {out}: holds a bundle already ({', '.join(held)}); pass --force to replace it")
    scenario = _perception_scenario(args)
    if scenario is None:
        return 2
    capture = capture_at_gdp(args.gdp, scenario)
    p_ws = np.array([*scenario.workspace.center, 0.0])
    markers = marker_specs(scenario)
    result = calibrate(capture.rgb, capture.depth, capture.camera, markers, p_ws)
    err = calibration_errors(result, capture, p_ws)
    extra = {"gdp": args.gdp, "objects": [o.name for o in scenario.objects], "seed": scenario.seed,
             "depth_noise": scenario.camera.depth_noise, "errors": err}
    out = write_bundle(Path(args.out), capture.rgb, capture.depth, capture.camera, result, markers, p_ws,
                       scenario.workspace.size, capture.X_WC_true, extra)
    print(f"wrote {out}/ (rgb.png, depth.npy, depth_mm.png, camera.json, calibration.json, overlay.png); "
          f"calibration {'found' if result.found else 'not found: ' + result.reason}")
    _emit(args, {"out": str(out), "gdp": args.gdp, **err})
    return 0


def cmd_dataset(args) -> int:
    from drake_grasp.cli.objects import resolve_objects

    ex = executor_choice(args)
    args.workers = checked_workers(args.workers, args=args)
    if args.relabel and (ex["executor"] != "local" or args.objects):
        raise UsageError("--relabel: runs on the local pool from the folder's own dataset.json; drop "
                         + ("--executor ray" if ex["executor"] != "local" else "--objects"))
    objects = tuple(resolve_objects(args.objects, "--objects")) if args.objects else ()
    hold_check = None
    if args.holds and not args.relabel:  # the tables, before the folder is made (generate reuses them)
        from drake_grasp.niryo.dataset import DatasetError, hold_tables

        try:
            hold_check = hold_tables(args.holds, objects, args.workers, progress=True)
        except DatasetError as e:
            raise UsageError(str(e)) from None
    output_folder(args.out)  # after every check of the flags: a refused command creates nothing
    if args.relabel:
        from drake_grasp.niryo.dataset import RelabelError, relabel

        try:
            summary = relabel(args.out, args.seed, args.workers, holds_dir=args.holds)
        except RelabelError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print(f"{summary['relabelled']} scenes of {args.out} relabelled in {summary['wall_s']:.0f} s; "
              f"{summary['mean_positives']:.1f} positive rectangles per scene, {summary['empty_scenes']} without any")
        _emit(args, summary)
        return 0
    from drake_grasp.core.errors import DrakeGraspError
    from drake_grasp.core.store import Interrupted
    from drake_grasp.niryo.dataset import DatasetError, generate

    try:
        summary = generate(args.out, args.scenes, args.seed, args.workers, objects=objects, holds_dir=args.holds,
                           hold_check=hold_check, **ex)
    except DatasetError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except Interrupted:  # Ctrl-C / SIGTERM: the command line says what is kept (exit 130)
        raise
    except DrakeGraspError as e:  # a node without the objects or weights of this machine
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"{summary['written']} scenes written to {args.out} in {summary['wall_s']:.0f} s "
          f"({summary['scenes_per_s'] or 0:.1f}/s); {summary['mean_positives'] or 0:.1f} positive rectangles "
          f"per scene, {summary['empty_scenes']} scenes without any")
    _emit(args, summary)
    return 0


def cmd_train(args) -> int:
    import torch

    from drake_grasp.core.errors import WeightsError
    from drake_grasp.niryo.grconvnet import GRConvNetConfig
    from drake_grasp.niryo.train import train_and_save

    training_out(args)
    torch.set_num_threads(args.threads)
    try:
        extra = train_and_save(args.data, args.out, GRConvNetConfig(channels=args.channels, modality=args.modality),
                               epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                               val_fraction=args.val_fraction, max_minutes=args.max_minutes, bf16=not args.fp32,
                               init_path=args.init, extra_data=args.extra_data, stop_after=args.stop_after,
                               resume=args.resume, command=training_command(), quality_target=args.quality_target,
                               log=lambda m: print(m, flush=True))
    except WeightsError as e:
        print(f"error: --init: {e}", file=sys.stderr)
        return 2
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"saved {args.out} and its model card {extra['card']}: image-wise {extra['image_wise_accuracy']}, "
          f"object-wise {extra['object_wise_accuracy']}")
    _emit(args, {k: v for k, v in extra.items() if k != "history"})
    return 0


def cmd_eval(args) -> int:
    import torch

    from drake_grasp.core.errors import WeightsError
    from drake_grasp.niryo.runtime import InferenceConfig
    from drake_grasp.niryo.train import evaluate_weights

    torch.set_num_threads(args.threads)
    try:
        img, obj = evaluate_weights(args.weights, args.data, all_test=args.all, seed=args.seed,
                                    val_fraction=args.val_fraction, metric=args.metric,
                                    inference=InferenceConfig(runtime=args.runtime), ranking=args.ranking)
    except (WeightsError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    def line(name, r):
        return f"{name}: {r['accuracy']} on {r['images']} images"

    if args.metric == "reference":
        print(f"reference metric: {line('image-wise', img)}; {line('object-wise (unseen shapes)', obj)}")
    else:
        print(f"{line('image-wise', img)}; {line('object-wise (unseen shapes)', obj)}; "
              f"{img['mean_inference_ms']:.1f} ms per image")
        if args.metric == "both":
            print(f"reference metric: {line('image-wise', img['reference'])}; "
                  f"{line('object-wise (unseen shapes)', obj['reference'])}")
    out = {"metric": args.metric, "image_wise_accuracy": img["accuracy"], "object_wise_accuracy": obj["accuracy"],
           "images": img["images"], "object_wise_images": obj["images"], "weights": str(args.weights)}
    if args.metric != "reference":
        out["ranking"] = args.ranking
        out["mean_inference_ms"] = img["mean_inference_ms"]
    if args.metric == "both":
        out["reference"] = {"image_wise_accuracy": img["reference"]["accuracy"], "images": img["reference"]["images"],
                            "object_wise_accuracy": obj["reference"]["accuracy"],
                            "object_wise_images": obj["reference"]["images"]}
    _emit(args, out)
    return 0


def cmd_detect(args) -> int:
    import cv2
    import numpy as np
    from pydrake.math import RollPitchYaw

    from drake_grasp.niryo.detector import detect, draw_grasps, grasp_pose
    from drake_grasp.core.errors import WeightsError
    from drake_grasp.niryo.grconvnet import load_model
    from drake_grasp.niryo.bundle import BundleError, read_bundle
    from drake_grasp.niryo.runtime import InferenceConfig, runtime_model

    try:
        bundle = read_bundle(args.bundle)
        model = runtime_model(load_model(args.weights), InferenceConfig(runtime=args.runtime))
    except (BundleError, WeightsError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out_png = writable_file(args.out if args.out else bundle.path / "detections.png", "--out")
    cal = bundle.calibration
    if not cal.get("found") or bundle.X_WC is None or not cal.get("workspace_center_px"):
        print(f"error: {bundle.path}: the bundle's calibration found no marker ({cal.get('reason')}); "
              "nothing to crop around", file=sys.stderr)
        return 2
    det = detect(model, bundle.rgb, bundle.depth, cal["workspace_center_px"], n=args.n)
    rows = []
    for g in det.grasps:
        G = grasp_pose(g, bundle.camera, bundle.X_WC)
        rows.append({**g.as_dict(), "X_WG": {"xyz": [float(v) for v in G.X_WG.translation()],
                                             "rpy": [float(v) for v in RollPitchYaw(G.X_WG.rotation()).vector()]},
                     "opening_m": G.width})
    if not cv2.imwrite(str(out_png), draw_grasps(bundle.rgb, det.grasps)):
        raise UsageError(f"--out {out_png}: could not be written (an image file name: .png, .jpg)")
    for k, r in enumerate(rows, 1):
        print(f"{k}. q={r['quality']:.2f} centre=({r['center_px'][0]:.0f}, {r['center_px'][1]:.0f}) px "
              f"angle={r['angle_deg']:.0f} deg width={r['width_px']:.0f} px -> "
              f"xyz=({', '.join(f'{v:.3f}' for v in r['X_WG']['xyz'])}) m")
    if not rows and not np.isfinite(bundle.depth).any() or not rows and not (np.nan_to_num(bundle.depth) > 0).any():
        print(f"note: {bundle.path}: the depth image has no valid pixel (all zero, NaN or inf): nothing to detect on",
              file=sys.stderr)
    print(f"{len(rows)} grasps, inference {det.inference_ms:.1f} ms; drawn in {out_png}")
    _emit(args, {"grasps": rows, "inference_ms": det.inference_ms, "total_ms": det.total_ms, "image": str(out_png)})
    return 0 if rows else 1


# ---- parsers ---------------------------------------------------------------------------------
def add_commands(sub) -> None:
    """The Niryo system's top-level commands."""
    p = sub.add_parser("pick", help="pick one object with a grasp from its known geometry (no perception)")
    p.add_argument("--object", help="catalogue object, object library entry or mesh/model file")
    p.add_argument("--pose", default="0", help="catalogue pose, by index or name (default 0)")
    p.add_argument("--seed", type=seed, default=0, help="seeds the object's pose jitter (+-3 mm, +-3 deg)")
    p.add_argument("--scenario", help="a scenario YAML file instead of the catalogue pose")
    p.add_argument("--time-step", type=time_step, default=None, help="plant time step in seconds (default: the scenario's, 0.01)")
    p.add_argument("--meshcat", action="store_true", help="serve a live Meshcat view on localhost")
    p.add_argument("--record", metavar="FILE.html", help="write an offline Meshcat replay")
    p.add_argument("--json", action="store_true", help="last stdout line is a JSON trial record")
    p.set_defaults(func=cmd_pick)

    d = sub.add_parser("demo", help="the main job: the full GR-ConvNet pipeline, one trial per object")
    d.add_argument("--objects", nargs="+", default=list(CATALOGUE),
                   help="catalogue objects, object library entries or mesh/model files (default: the catalogue)")
    d.add_argument("--out", default="runs/demo", help="output folder (a previous demo's outputs there are replaced)")
    d.add_argument("--force", action="store_true", help="replace the results in --out even if they are not a demo's")
    d.add_argument("--workers", type=count, default=2)
    d.add_argument("--seed", type=seed, default=0)
    d.add_argument("--json", action="store_true")
    d.set_defaults(func=cmd_demo)

    def perception_args(p):
        p.add_argument("--object", default="cube", help="object in the scene (default cube): catalogue, library or file")
        p.add_argument("--pose", default="0", help="its catalogue pose")
        p.add_argument("--scenario", help="a scenario YAML file instead of --object/--pose")
        p.add_argument("--seed", type=seed, default=0, help="seeds the depth noise")
        p.add_argument("--no-noise", action="store_true", help="turn the RealSense-like depth noise off")
        p.add_argument("--json", action="store_true")

    c = sub.add_parser("calibrate", help="move to a grasp detection pose, calibrate from ArUco, report errors")
    c.add_argument("--gdp", required=True, choices=["right", "perpendicular", "left", "all"])
    c.add_argument("--no-depth", action="store_true", help="corners and PnP only (no depth refinement)")
    perception_args(c)
    c.set_defaults(func=cmd_calibrate)

    cp = sub.add_parser("capture", help="capture an RGB-D bundle from a grasp detection pose")
    cp.add_argument("--gdp", required=True, choices=["right", "perpendicular", "left"])
    cp.add_argument("--out", required=True, help="output folder")
    cp.add_argument("--force", action="store_true", help="replace a bundle already in --out")
    perception_args(cp)
    cp.set_defaults(func=cmd_capture)

    dt = sub.add_parser("detect", help="run the GR-ConvNet grasp detector on a capture bundle")
    dt.add_argument("--bundle", required=True)
    dt.add_argument("--weights", default=str(DEFAULT_GRCONVNET))
    dt.add_argument("--n", type=count, default=5, help="grasps to report")
    dt.add_argument("--runtime", choices=["torch", "onnx", "auto"], default="torch", help="how GR-ConvNet runs: torch (default, the reference), onnx (ONNX Runtime on a rewritten graph: "
                    "maps within ~1e-6 of torch, 1 thread ~2x faster, docs/performance.md), auto (onnx when installed)")
    dt.add_argument("--out", help="PNG to draw into (default BUNDLE/detections.png)")
    dt.add_argument("--json", action="store_true")
    dt.set_defaults(func=cmd_detect)


def add_experiment(sub) -> None:
    e = sub.add_parser("niryo", help="the Niryo GR-ConvNet protocol (5 objects x poses x 3 GDPs x 7 trials)",
                       description="The source's protocol: every object in each of its catalogue poses, seen from "
                                   "each grasp detection pose (GDP), 7 trials each; one SQLite row per trial.")
    e.add_argument("--objects", nargs="+", default=list(CATALOGUE),
                   help="catalogue objects, object library entries or mesh/model files; an imported object's "
                        "protocol poses are its physics-checked rest poses (default: the catalogue)")
    e.add_argument("--detector", default="grconvnet",
                   help="grasp detector: a registered one (grconvnet, geometric) or package.module:factory "
                        "(docs/objects.md); default grconvnet")
    e.add_argument("--weights", default=None, metavar="FILE.pt",
                   help=f"GR-ConvNet weights to run (default {DEFAULT_GRCONVNET}), e.g. a network fine-tuned with "
                        "`train grconvnet --init ...`; the campaign records their SHA-256")
    e.add_argument("--poses", type=count, default=3, help="catalogue poses per object (default 3)")
    e.add_argument("--gdps", nargs="+", default=GDPS, choices=GDPS)
    e.add_argument("--trials", type=count, default=7, help="trials per scene and GDP (default 7)")
    e.add_argument("--approach", choices=["camera", "vertical"], default="vertical",
                   help="execute grasps straight down (default) or along the camera's optical axis")
    e.add_argument("--view", choices=["source", "fit"], default="source",
                   help="GR-ConvNet's crop: source (default) always 224 pixels at the workspace centre; "
                        "fit zooms out onto an object too large for it (niryo.view, docs/objects.md)")
    e.add_argument("--ranking", choices=RANKINGS, default=DEFAULT_RANKING,
                   help=f"GR-ConvNet's decoder: rank peaks by quality (the reference code's) or by quality x angle "
                        f"certainty (default {DEFAULT_RANKING}; docs/studies/grconvnet_training.md)")
    e.add_argument("--grasp-height", choices=GRASP_HEIGHTS, default=DEFAULT_GRASP_HEIGHT,
                   help=f"how low a vertical GR-ConvNet grasp goes: top (1.5 cm below the top between the jaws, the rule "
                        f"before 2026-12-25) or widest (default {DEFAULT_GRASP_HEIGHT}: no higher than where the object is "
                        f"widest; niryo.heights, docs/studies/grasp_height.md)")
    e.add_argument("--workers", type=count, default=2)
    add_executor_args(e)
    e.add_argument("--seed", type=seed, default=0)
    e.add_argument("--out", default="runs/niryo", help="campaign folder (default runs/niryo)")
    e.add_argument("--resume", action="store_true", help="skip the trials already in OUT/results.sqlite")
    e.add_argument("--retry-errors", action="store_true",
                   help="with --resume: run the stored trials whose record is an error again")
    e.add_argument("--images", action="store_true", help="save each trial's image with its chosen grasp")
    e.add_argument("--json", action="store_true")
    e.set_defaults(func=cmd_experiment)


def add_dataset(sub) -> None:
    ds = sub.add_parser("grconvnet", help="rendered RGB-D scenes with grasp rectangles, in the Cornell format")
    ds.add_argument("--out", required=True)
    ds.add_argument("--scenes", type=count, default=3500)
    ds.add_argument("--seed", type=seed, default=0)
    ds.add_argument("--workers", type=count, default=2)
    ds.add_argument("--relabel", action="store_true", help="rewrite the ground-truth rectangles of the dataset in "
                    "--out (every executable grasp) from its saved depth images, without rendering")
    ds.add_argument("--objects", nargs="+", default=None, metavar="OBJECT",
                    help="draw the scenes from these objects only, in their rest poses (catalogue names, object "
                    "library entries or mesh/model files; no unseen split); default the catalogue at three scales "
                    "and the procedural shapes. Add such a folder to training with `train grconvnet --extra-data`")
    ds.add_argument("--holds", default=None, metavar="DIR",
                    help="hold tables (`drake-grasp holds build grconvnet --out DIR`): a grasp the Niryo pick would "
                    "execute straight down is a rectangle only if it held in the gripper-only physics test (grasps "
                    "executable along the viewing ray only stay unchecked); with --relabel, rewrites the labels so")
    add_executor_args(ds)
    ds.add_argument("--json", action="store_true")
    ds.set_defaults(func=cmd_dataset)


def add_train(sub) -> None:
    tr = sub.add_parser("grconvnet", help="train GR-ConvNet on a Cornell-format folder")
    tr.add_argument("--data", required=True, help="a Cornell-format folder (ours or the real Cornell set)")
    tr.add_argument("--out", default=str(DEFAULT_GRCONVNET), help=f"weights to write (default {DEFAULT_GRCONVNET})")
    tr.add_argument("--channels", type=count, default=16)
    tr.add_argument("--modality", choices=["rgbd", "depth"], default="rgbd")
    tr.add_argument("--epochs", type=count, default=12)
    tr.add_argument("--batch-size", type=count, default=8)
    tr.add_argument("--lr", type=positive, default=1e-3)
    tr.add_argument("--val-fraction", type=fraction, default=0.1)
    add_budget_args(tr)
    tr.add_argument("--threads", type=count, default=2)
    tr.add_argument("--fp32", action="store_true", help="no bfloat16 autocast in training (slower on CPUs with AVX-512, much faster on those without)")
    tr.add_argument("--init", help="continue training from these weights (their config is kept)")
    tr.add_argument("--force", action="store_true", help="replace the weights file --out if it exists (and "
                    "discard an interrupted run's checkpoint OUT.resume)")
    tr.add_argument("--resume", action="store_true",
                    help="go on from the checkpoint OUT.resume that an interrupted run of the same command left "
                    "(written every 10 min, after each epoch and on Ctrl-C/SIGTERM); the result equals an "
                    "uninterrupted run's")
    tr.add_argument("--extra-data", action="append", default=[], metavar="DIR",
                    help="another Cornell-format folder whose seen-shape scenes are added to the training images "
                    "only (repeatable; validation and held-out images stay those of --data)")
    tr.add_argument("--quality-target", choices=["grasp", "angle_correct", "ranked"], default="grasp",
                    help="the quality map's target: grasp (default, the published one: 1 on each rectangle's core), "
                         "angle_correct (kept only where the network's own angle is within 30 deg of the target's) or "
                         "ranked (grasp, plus a term that ranks the blurred map's highest right peak above its "
                         "highest wrong one: niryo.grconvnet.peak_ranking_loss)")
    tr.add_argument("--seed", type=seed, default=0)
    tr.add_argument("--json", action="store_true")
    tr.set_defaults(func=cmd_train)


def add_eval(sub) -> None:
    ev = sub.add_parser("grconvnet", help="the Cornell metric on held-out data")
    ev.add_argument("--data", required=True)
    ev.add_argument("--weights", default=str(DEFAULT_GRCONVNET), help=f"default {DEFAULT_GRCONVNET}")
    ev.add_argument("--val-fraction", type=fraction, default=0.1)
    ev.add_argument("--all", action="store_true", help="every image of --data is test data (a folder generated "
                    "with another --seed after training, never trained on)")
    ev.add_argument("--metric", choices=["exact", "reference", "both"], default="exact",
                    help="exact: the project's Cornell metric (crops with ground truth, rectangles in the crop); "
                    "reference: as the GR-ConvNet reference code scores it (border-excluded peaks, pixel-counted IoU, "
                    "rounded corners, every image and all its ground truth); both")
    ev.add_argument("--ranking", choices=RANKINGS, default=DEFAULT_RANKING,
                    help=f"the exact metric's decoder: rank peaks by quality or by quality x angle certainty "
                         f"(default {DEFAULT_RANKING}, niryo.preprocess); the reference metric ranks by quality")
    ev.add_argument("--runtime", choices=["torch", "onnx", "auto"], default="torch", help="how GR-ConvNet runs: torch (default, the reference), onnx (ONNX Runtime on a rewritten graph: "
                    "maps within ~1e-6 of torch, 1 thread ~2x faster, docs/performance.md), auto (onnx when installed)")
    ev.add_argument("--threads", type=count, default=2)
    ev.add_argument("--seed", type=seed, default=0)
    ev.add_argument("--json", action="store_true")
    ev.set_defaults(func=cmd_eval)
