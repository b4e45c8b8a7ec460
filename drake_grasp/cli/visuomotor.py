"""The visuomotor subcommands of `drake-grasp` (dataset / train / eval / experiment visuomotor,
plot visuomotor); wired into the parser by drake_grasp.cli.main."""

from __future__ import annotations

import sys
from pathlib import Path


from drake_grasp.cli.common import _emit


def cmd_dataset(args) -> int:
    from drake_grasp.visuomotor.dataset import generate

    if args.on_policy:
        return _cmd_on_policy(args)
    if args.relabel:
        return _cmd_relabel(args)
    if args.images < 1:
        print(f"error: --images must be >= 1, not {args.images}", file=sys.stderr)
        return 2
    try:
        s = generate(args.out, args.images, args.seed, args.workers)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{s['written']} images written to {args.out} in {s['wall_s']:.0f} s "
          f"({s['images_per_s'] or 0:.1f} images/s); {s['images']} in the folder")
    _emit(args, s)
    return 0


def _cmd_relabel(args) -> int:
    from drake_grasp.visuomotor.dataset import relabel

    try:
        s = relabel(args.out, args.workers)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{s['relabelled']} of {s['chunks']} chunks of {args.out} relabelled with cost metric version "
          f"{s['metric_version']} in {s['wall_s']:.0f} s (the others had it already)")
    _emit(args, s)
    return 0


def _cmd_on_policy(args) -> int:
    from drake_grasp.visuomotor.onpolicy import CollectionError, collect
    from drake_grasp.visuomotor.trial import weight_paths

    weights = weight_paths(args.weights)  # none given: the default pair, as the experiments
    try:
        s = collect(args.out, args.trials, weights, args.seed, args.workers)
    except CollectionError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{s['written']} on-policy images written to {args.out} in {s['wall_s']:.0f} s "
          f"({s['images_per_s'] or 0:.1f} images/s) from {s['trials']} closed-loop approaches driven by {' + '.join(weights)}; "
          f"their mean final distance to the closest true grasp {_cm(s['mean_final_distance_m'])} cm")
    _emit(args, s)
    return 0


def cmd_train(args) -> int:
    import torch

    from drake_grasp.visuomotor.dataset import load
    from drake_grasp.visuomotor.costtogo import evaluate, save_model, train

    from drake_grasp.visuomotor.costtogo import CostToGoConfig, load_model, training_device
    from drake_grasp.core.errors import WeightsError

    torch.set_num_threads(args.threads)
    try:  # before the data is loaded
        training_device(args.device)
    except ValueError as e:
        print(f"error: --device: {e}", file=sys.stderr)
        return 2
    if args.offset_frequencies < 0:
        print(f"error: --offset-frequencies must be >= 0, got {args.offset_frequencies}", file=sys.stderr)
        return 2
    dirs = [str(Path(d).resolve()) for d in [args.data, *args.extra_data]]
    if len(set(dirs)) < len(dirs):
        print("error: a data folder is given twice (--data / --extra-data): its images would count twice",
              file=sys.stderr)
        return 2
    try:
        data = load(args.data)
        extra_sets = [load(d) for d in args.extra_data]
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    init = None
    if args.init:
        try:
            init = load_model(args.init)
        except WeightsError as e:
            print(f"error: --init: {e}", file=sys.stderr)
            return 2
    cfg = CostToGoConfig(conv1=args.conv1, conv2=args.conv2, hidden=args.hidden, pool2=args.pool2,
                         offset_frequencies=args.offset_frequencies, offset_gate=args.offset_gate)
    model, info = train(data, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                        max_minutes=args.max_minutes, config=cfg, extra=extra_sets, init=init, device=args.device)
    img = evaluate(model, data.subset(data.test & ~data.unseen))
    obj = evaluate(model, data.subset(data.unseen))
    from drake_grasp.visuomotor.cost import METRIC_VERSION

    extra = {"data": str(args.data), "images": len(data), "metric_version": METRIC_VERSION,
             "seed": args.seed, "lr": args.lr, "batch_size": args.batch_size,
             "epochs": args.epochs, "image_wise": img, "object_wise": obj,
             "best_epoch": info["best_epoch"], "history": info["history"], "device": info["device"],
             "command": "drake-grasp " + " ".join(sys.argv[1:])}
    if init is not None:
        extra["init"] = str(args.init)
    if extra_sets:
        extra["extra_data"] = [{"data": str(d), "images": len(e), "held_out": evaluate(model, e.subset(e.test))}
                               for d, e in zip(args.extra_data, extra_sets)]
    save_model(model, args.out, extra)
    from drake_grasp.visuomotor.card import write_costtogo_card

    card = write_costtogo_card(args.out)
    onp = "".join(f", {_cm(e['held_out']['l1_m'])} cm (held-out images of {e['data']})"
                  for e in extra.get("extra_data", []))
    print(f"saved {args.out} and {card}: held-out L1 {_cm(img['l1_m'])} cm (seen shapes), "
          f"{_cm(obj['l1_m'])} cm (unseen shapes){onp}")
    _emit(args, {k: v for k, v in extra.items() if k != "history"})
    return 0


def cmd_eval(args) -> int:
    from drake_grasp.visuomotor.dataset import load
    from drake_grasp.visuomotor.costtogo import evaluate, load_model
    from drake_grasp.core.errors import WeightsError

    try:
        model = load_model(args.weights)
        data = load(args.data)
    except (WeightsError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    img = evaluate(model, data.subset(data.test & ~data.unseen))
    obj = evaluate(model, data.subset(data.unseen))
    print(f"held-out L1: {_cm(img['l1_m'])} cm on {img['images']} images of seen shapes, "
          f"{_cm(obj['l1_m'])} cm on {obj['images']} images of unseen shapes")
    _emit(args, {"image_wise": img, "object_wise": obj, "weights": str(args.weights)})
    return 0


def _cm(v):
    return "n/a" if v is None else f"{v * 100:.2f}"


def cmd_experiment(args) -> int:
    from drake_grasp.core.store import StoreError
    from drake_grasp.visuomotor.trial import run_campaign, summarise, visuomotor_specs

    try:
        specs = visuomotor_specs(args.scenario, args.method, args.trials, args.seed, args.iterations, args.motion_noise,
                                  args.weights)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.retry_errors and not args.resume:
        print("error: --retry-errors needs --resume (it reruns stored trials)", file=sys.stderr)
        return 2
    print(f"visuomotor {args.scenario} / {args.method} / motion noise {'on' if args.motion_noise else 'off'}: "
          f"{len(specs)} trials of up to {args.iterations} iterations -> {args.out}/results.sqlite", flush=True)
    try:
        records = run_campaign(specs, args.out, workers=args.workers, resume=args.resume,
                               retry_errors=args.retry_errors)
    except StoreError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    s = summarise(records)
    lo, hi = s["success_rate_ci95"]
    print(f"success {s['successes']}/{s['trials']} = {s['success_rate'] * 100:.1f} % [{lo * 100:.1f}, {hi * 100:.1f}]; "
          f"mean distance to the closest true grasp {_cm(s['mean_init_distance_m'])} cm at the start, "
          f"{_cm(s['mean_final_distance_m'])} cm at the end; {s['errors']} errors")
    _emit(args, {"scenario": args.scenario, "method": args.method, "motion_noise": args.motion_noise, **s})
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
