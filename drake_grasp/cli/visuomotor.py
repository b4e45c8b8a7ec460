"""The visuomotor system's commands: experiment / dataset / train / eval visuomotor and its plots.
Argument parsing and printing only: the work is done by drake_grasp.visuomotor.

Each command imports the package modules it runs inside its function: pydrake and torch cost seconds
to import, and `--help` or an unrelated command should not pay for them."""

from __future__ import annotations

import sys


from drake_grasp.cli.common import (
    UsageError,
    _emit,
    add_budget_args,
    add_executor_args,
    checked_workers,
    executor_choice,
    count,
    nonnegative,
    output_folder,
    positive,
    seed,
    training_command,
    training_out,
)
from drake_grasp.core.paths import DEFAULT_COSTTOGO, DEFAULT_PAIR_TEXT, DEFAULT_VISUOMOTOR_NETWORKS, ROOT

SCENARIOS = ["single", "clutter", "clutter-moving"]
METHODS = ["ctr", "reg", "reg+ctr", "gpd", "oracle"]


def cmd_dataset(args) -> int:
    from drake_grasp.cli.objects import resolve_objects

    ex = executor_choice(args)
    args.workers = checked_workers(args.workers, args=args)
    if args.objects and (args.on_policy or args.relabel):
        raise UsageError("--objects: for offline data only (--on-policy collects on the training shapes; "
                         "--relabel uses the folder's own objects)")
    if args.relabel and ex["executor"] != "local":
        raise UsageError("--relabel: runs on the local pool; drop --executor ray")
    objects = tuple(resolve_objects(args.objects, "--objects")) if args.objects else ()
    hold_check = None
    if args.holds:
        if args.on_policy:
            raise UsageError("--holds: for offline data and --relabel (on-policy labels come from the trials' own "
                             "ground truth)")
        if not args.relabel:
            from drake_grasp.visuomotor.dataset import check_hold_tables

            try:  # before the folder is made; generate() reuses the tables read here
                hold_check = check_hold_tables(args.holds, objects, height=args.hold_height)
            except ValueError as e:
                raise UsageError(str(e)) from None
    output_folder(args.out)  # after every check of the flags: a refused command creates nothing
    from drake_grasp.core.errors import DrakeGraspError
    from drake_grasp.core.store import Interrupted
    from drake_grasp.visuomotor.dataset import generate

    if args.on_policy:
        return _cmd_on_policy(args, ex)
    if args.relabel:
        return _cmd_relabel(args)
    if args.images < 1:
        print(f"error: --images must be >= 1, not {args.images}", file=sys.stderr)
        return 2
    try:
        s = generate(args.out, args.images, args.seed, args.workers, objects=objects, holds_dir=args.holds,
                     hold_height=args.hold_height, hold_check=hold_check, **ex)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except Interrupted:  # Ctrl-C / SIGTERM: the command line says what is kept (exit 130)
        raise
    except DrakeGraspError as e:  # a node without this machine's objects
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"{s['written']} images written to {args.out} in {s['wall_s']:.0f} s "
          f"({s['images_per_s'] or 0:.1f} images/s); {s['images']} in the folder")
    _emit(args, s)
    return 0


def _cmd_relabel(args) -> int:
    from drake_grasp.visuomotor.dataset import relabel

    try:
        s = relabel(args.out, args.workers, holds_dir=args.holds, hold_height=args.hold_height)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{s['relabelled']} of {s['chunks']} chunks of {args.out} relabelled with cost metric version "
          f"{s['metric_version']}" + (f", from the true grasps that held ({args.holds})" if args.holds else "")
          + f" in {s['wall_s']:.0f} s (the others had these labels already)")
    _emit(args, s)
    return 0


def _cmd_on_policy(args, ex) -> int:
    from drake_grasp.core.errors import DrakeGraspError
    from drake_grasp.core.store import Interrupted
    from drake_grasp.visuomotor.onpolicy import CollectionError, collect
    from drake_grasp.visuomotor.trial import weight_paths

    weights = weight_paths(args.weights)  # none given: the default pair, as the experiments
    try:
        s = collect(args.out, args.trials, weights, args.seed, args.workers, **ex)
    except CollectionError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except Interrupted:  # Ctrl-C / SIGTERM: the command line says what is kept (exit 130)
        raise
    except DrakeGraspError as e:  # a node with other weights (NodeWeightsError names it)
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"{s['written']} on-policy images written to {args.out} in {s['wall_s']:.0f} s "
          f"({s['images_per_s'] or 0:.1f} images/s) from {s['trials']} closed-loop approaches driven by {' + '.join(weights)}; "
          f"their mean final distance to the closest true grasp {_cm(s['mean_final_distance_m'])} cm")
    _emit(args, s)
    return 0


def cmd_train(args) -> int:
    import torch

    from drake_grasp.core.errors import WeightsError
    from drake_grasp.visuomotor.costtogo import CostToGoConfig
    from drake_grasp.visuomotor.training import train_and_save

    if args.offset_frequencies < 0:
        print(f"error: --offset-frequencies must be >= 0, got {args.offset_frequencies}", file=sys.stderr)
        return 2
    training_out(args)  # after the flags' own checks: --force discards a checkpoint only for a run that starts
    torch.set_num_threads(args.threads)
    cfg = CostToGoConfig(conv1=args.conv1, conv2=args.conv2, hidden=args.hidden, pool2=args.pool2,
                         offset_frequencies=args.offset_frequencies, offset_gate=args.offset_gate)
    try:
        meta = train_and_save(args.data, args.out, cfg, extra_data=args.extra_data, init_path=args.init,
                              epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                              max_minutes=args.max_minutes, device=args.device, stop_after=args.stop_after,
                              resume=args.resume, log=lambda m: print(m, flush=True),
                              command=training_command())
    except WeightsError as e:
        print(f"error: --init: {e}", file=sys.stderr)
        return 2
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    img, obj = meta["image_wise"], meta["object_wise"]
    onp = "".join(f", {_cm(e['held_out']['l1_m'])} cm (held-out images of {e['data']})"
                  for e in meta.get("extra_data", []))
    print(f"saved {args.out} and {meta['card']}: held-out L1 {_cm(img['l1_m'])} cm (seen shapes), "
          f"{_cm(obj['l1_m'])} cm (unseen shapes){onp}")
    _emit(args, {k: v for k, v in meta.items() if k not in ("history", "card")})
    return 0


def cmd_eval(args) -> int:
    from drake_grasp.core.errors import WeightsError
    from drake_grasp.visuomotor.training import evaluate_weights

    try:
        img, obj = evaluate_weights(args.weights, args.data)
    except (WeightsError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"held-out L1: {_cm(img['l1_m'])} cm on {img['images']} images of seen shapes, "
          f"{_cm(obj['l1_m'])} cm on {obj['images']} images of unseen shapes")
    _emit(args, {"image_wise": img, "object_wise": obj, "weights": str(args.weights)})
    return 0


def _cm(v):
    return "n/a" if v is None else f"{v * 100:.2f}"


def _check_weights(method: str, weights) -> None:
    """Every weights file of a network campaign loaded once before any trial: a bad file (empty,
    truncated, another network's, a missing or edited .json) is one error now, not an error record
    per trial in a store then tied to the bad file's SHA-256."""
    from drake_grasp.core.errors import WeightsError
    from drake_grasp.visuomotor.costtogo import load_model
    from drake_grasp.visuomotor.trial import NETWORK_METHODS, weight_paths

    if method not in NETWORK_METHODS:
        return
    for w in weight_paths(weights or None):
        try:
            load_model(w)
        except WeightsError as e:
            raise UsageError(f"--weights: {e}") from None


def cmd_experiment(args) -> int:
    from drake_grasp.core.store import StoreError
    from drake_grasp.visuomotor.config import load_config
    from drake_grasp.visuomotor.trial import run_campaign, summarise, visuomotor_specs, weight_paths

    try:
        # the config file (default: the defaults), with the flags given laid over it
        from drake_grasp.cli.objects import resolve_objects

        objects = tuple(resolve_objects(args.objects, "--objects")) if args.objects else None
        config = load_config(args.config, scenario=args.scenario, method=args.method, trials=args.trials,
                             seed=args.seed, iterations=args.iterations, motion_noise=args.motion_noise,
                             weights=None if args.weights is None else tuple(weight_paths(args.weights)),
                             objects=objects)
        specs = visuomotor_specs(config.scenario, config.method, config.trials, config.seed, config.iterations,
                                 config.motion_noise, config=config)
    except ValueError as e:
        raise UsageError(str(e)) from None
    if args.print_config:
        from drake_grasp.visuomotor.config import dump_config

        print(dump_config(config), end="")
        return 0
    if args.retry_errors and not args.resume:
        raise UsageError("--retry-errors needs --resume (it reruns stored trials)")
    workers = checked_workers(args.workers, len(specs))
    _check_weights(config.method, config.weights)
    print(f"visuomotor {config.scenario} / {config.method} / motion noise {'on' if config.motion_noise else 'off'}: "
          f"{len(specs)} trials of up to {config.iterations} iterations -> {args.out}/results.sqlite", flush=True)
    try:
        records = run_campaign(specs, args.out, workers=workers, resume=args.resume, retry_errors=args.retry_errors,
                               **executor_choice(args))
    except StoreError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    s = summarise(records)
    lo, hi = s["success_rate_ci95"]
    print(f"success {s['successes']}/{s['trials']} = {s['success_rate'] * 100:.1f} % [{lo * 100:.1f}, {hi * 100:.1f}]; "
          f"mean distance to the closest true grasp {_cm(s['mean_init_distance_m'])} cm at the start, "
          f"{_cm(s['mean_final_distance_m'])} cm at the end; {s['errors']} errors")
    _emit(args, {"scenario": config.scenario, "method": config.method, "motion_noise": config.motion_noise, **s})
    return 0 if s["errors"] == 0 else 1


def cmd_plot(args) -> int:
    from drake_grasp.visuomotor.report import make_report

    try:
        out = make_report(args.run_dir)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {', '.join(out['files'])}")
    _emit(args, out)
    return 0


# ---- parsers ---------------------------------------------------------------------------------
def add_experiment(sub) -> None:
    e = sub.add_parser("visuomotor", help="a visuomotor campaign: one scenario x method x motion noise",
                       description="Trials of the closed-loop visuomotor controller (or a one-shot baseline) in "
                                   "one scenario; one SQLite row per trial, resumable.")
    e.add_argument("--config", metavar="FILE.yaml", help="a visuomotor configuration (docs/configuration.md): the "
                   "controller, policy and motion-noise settings and the campaign; the flags given lay over it")
    e.add_argument("--print-config", action="store_true", help="print the configuration these options give, as "
                   "YAML (a starting point for a --config file), and run nothing")
    e.add_argument("--scenario", default=None, choices=SCENARIOS, help="the scene (default: the config's, single)")
    e.add_argument("--objects", nargs="+", default=None,
                   help="draw the scenes from these objects (catalogue names, object library entries or mesh/model "
                        "files; clutter needs 5) instead of the default pool; recorded with their content hashes")
    e.add_argument("--method", default=None, choices=METHODS, help="the controller (default: the config's, ctr)")
    e.add_argument("--trials", type=count, default=None, help="trials (default: the config's, 400)")
    e.add_argument("--iterations", type=count, default=None, help="control iterations at most (default: the config's, 75)")
    e.add_argument("--motion-noise", action="store_true", default=None, help="perturb every commanded motion")
    e.add_argument("--weights", nargs="+", default=None,
                   help=f"ctr/reg/reg+ctr: the cost network's weights (default {DEFAULT_PAIR_TEXT}; "
                        "several files: the larger of their predictions); "
                        "a campaign is tied to its weights' SHA-256, so other weights need another --out")
    e.add_argument("--workers", type=count, default=2)
    add_executor_args(e)
    e.add_argument("--seed", type=seed, default=None, help="the campaign's seed (default: the config's, 0)")
    e.add_argument("--out", default="runs/visuomotor", help="campaign folder (default runs/visuomotor)")
    e.add_argument("--resume", action="store_true", help="skip the trials already in OUT/results.sqlite")
    e.add_argument("--retry-errors", action="store_true",
                   help="with --resume: run the stored trials whose record is an error again")
    e.add_argument("--json", action="store_true")
    e.set_defaults(func=cmd_experiment)


def add_dataset(sub) -> None:
    ds = sub.add_parser("visuomotor", help="64x64 depth images with cost-to-go labels (offline or on-policy)")
    ds.add_argument("--out", required=True)
    ds.add_argument("--images", type=count, default=100000, help="depth images to generate")
    ds.add_argument("--seed", type=seed, default=0)
    ds.add_argument("--workers", type=count, default=2)
    ds.add_argument("--relabel", action="store_true", help="rewrite the cost labels in --out with the current cost "
                    "metric (scenes rebuilt from the collection's seed, no rendering; resumable)")
    ds.add_argument("--holds", default=None, metavar="DIR", help="label from the true grasps that held in the "
                    "gripper-only physics test (the hold tables `drake-grasp holds build visuomotor --out DIR` "
                    "builds; with --relabel: relabel the folder so)")
    ds.add_argument("--hold-height", choices=("executed", "centre"), default="executed",
                    help="with --holds: which tables (holds build --height; default executed, the grasp as the "
                    "trial's motion closes it: docs/studies/hold_truth.md)")
    ds.add_argument("--on-policy", action="store_true", help="images of the closed loop driven by --weights in "
                    "physics trials on training shapes, labelled (a DAgger round)")
    ds.add_argument("--weights", nargs="+", default=None, help="--on-policy: the cost network(s) driving the loop "
                    "(several: combined as the experiments do; default the experiments' pair)")
    ds.add_argument("--trials", type=count, default=400, help="--on-policy: closed-loop approaches")
    ds.add_argument("--objects", nargs="+", default=None, metavar="OBJECT",
                    help="draw the scenes from these objects only, in their rest poses (catalogue names, object "
                    "library entries or mesh/model files; no unseen split); default the catalogue at three scales "
                    "and the procedural shapes")
    add_executor_args(ds)
    ds.add_argument("--json", action="store_true")
    ds.set_defaults(func=cmd_dataset)


def add_train(sub) -> None:
    tr = sub.add_parser("visuomotor", help="train the cost-to-go network on a `dataset visuomotor` folder")
    tr.add_argument("--data", required=True, help="a `dataset visuomotor` folder")
    tr.add_argument("--out", default=str(DEFAULT_COSTTOGO), help=f"weights to write (default {DEFAULT_COSTTOGO})")
    tr.add_argument("--epochs", type=count, default=12)
    tr.add_argument("--batch-size", type=count, default=256)
    tr.add_argument("--lr", type=positive, default=3e-4)
    add_budget_args(tr)
    tr.add_argument("--threads", type=count, default=2)
    tr.add_argument("--device", default="cpu", help="the torch device to train on (cpu, cuda, cuda:1); "
                    "the result is the same network on the CPU")
    tr.add_argument("--init", help="continue training from these weights (their config is kept)")
    tr.add_argument("--force", action="store_true", help="replace the weights file --out if it exists")
    tr.add_argument("--resume", action="store_true",
                    help="go on from the checkpoint OUT.resume that an interrupted run of the same command left "
                    "(written every 10 min, after each epoch and on Ctrl-C/SIGTERM); the result equals an "
                    "uninterrupted run's")
    tr.add_argument("--extra-data", action="append", default=[], metavar="DIR",
                    help="a `dataset visuomotor --on-policy` folder added to the training images (repeatable; "
                    "5 %% of its training images join the validation slice, its held-out trials are reported)")
    tr.add_argument("--conv1", type=count, default=32, help="filters of the first convolution")
    tr.add_argument("--conv2", type=count, default=32, help="filters of the second convolution")
    tr.add_argument("--hidden", type=count, default=256, help="units of the first fully connected layer")
    tr.add_argument("--pool2", type=count, default=2, help="max-pooling after the second convolution")
    tr.add_argument("--offset-frequencies", type=nonnegative, default=0, help="Fourier terms of the offset encoding "
                    "(0: x, y, cos 2θ, sin 2θ only)")
    tr.add_argument("--offset-gate", action="store_true", help="the first layer's offset weights depend on the "
                    "image; with --init of a plain network, it continues from that one with the gate added at zero")
    tr.add_argument("--seed", type=seed, default=0)
    tr.add_argument("--json", action="store_true")
    tr.set_defaults(func=cmd_train)


def add_eval(sub) -> None:
    ev = sub.add_parser("visuomotor", help="held-out L1 of a cost-to-go network")
    ev.add_argument("--data", required=True)
    ev.add_argument("--weights", default=str(DEFAULT_VISUOMOTOR_NETWORKS[0]),
                    help=f"default {DEFAULT_VISUOMOTOR_NETWORKS[0].relative_to(ROOT)}, the network methods' first network")
    ev.add_argument("--json", action="store_true")
    ev.set_defaults(func=cmd_eval)
