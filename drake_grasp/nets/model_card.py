"""Model cards: written from the metadata that training saved next to the weights, so every figure
in a card comes from the run that produced the weights."""

from __future__ import annotations

import json
from pathlib import Path

DATA_COMMAND = "drake-grasp dataset grconvnet --out data/grconvnet --scenes 3500 --seed 0"


GROUND_TRUTH = ("every antipodal grasp on the complete geometry (3000 surface samples per object) "
                "that a gripper approaching straight down or along the viewing ray executes with its "
                "fingers clear of the table and the other objects")


def write_grconvnet_card(weights, data_command: str = DATA_COMMAND) -> Path:
    """The card of GR-ConvNet weights, from their JSON: config, history, held-out metrics, and when
    present `training_rounds` (commands and the labels each used), `metrics_by_ground_truth` (the
    same weights scored against earlier label versions) and `notes`."""
    weights = Path(weights)
    meta = json.loads(weights.with_suffix(".json").read_text())
    cfg = meta["config"]
    size_mb = weights.stat().st_size / 1e6
    hist = meta.get("history", [])
    rows = "\n".join(f"| {h['epoch']} | {h['loss']:.4f} | {h['val_accuracy']:.3f} | {h['minutes']:.1f} |" for h in hist)

    def pct(v):
        return "n/a" if v is None else f"{100 * v:.1f} %"

    rounds = meta.get("training_rounds")
    if rounds:
        training = "\n".join(f"    {r['command']}" for r in rounds) + "\n\n" + "\n".join(
            f"- round {k}: {r.get('labels', '')}" for k, r in enumerate(rounds, 1))
    else:
        training = f"    {meta.get('command', '(command not recorded)')}"
    earlier = "".join(
        f"| {m['ground_truth']} | {pct(m.get('image_wise_accuracy'))} | {pct(m.get('object_wise_accuracy'))} |\n"
        for m in meta.get("metrics_by_ground_truth", []))
    earlier = ("\nThe same weights against earlier ground truth (stricter: fewer true grasps labelled):\n\n"
               "| ground truth | image-wise | object-wise |\n|---|---|---|\n" + earlier) if earlier else ""
    extras = [e for r in (rounds or []) for e in r.get("extra_data", [])] + list(meta.get("extra_data") or [])
    extra_lines = []
    for e in extras:
        line = f"    {e.get('command') or e['path']}   # training only: its {e['images']} seen-shape images"
        if line not in extra_lines:
            extra_lines.append(line)
    data_commands = "\n".join([f"    {data_command}"] + extra_lines)
    notes = "".join(f"- {n}\n" for n in meta.get("notes", []))
    notes = f"\n## Status and caveats\n{notes}" if notes else ""
    text = f"""# {weights.name}: GR-ConvNet, C = {cfg['channels']}, {cfg['modality'].upper()}

Generative residual grasp network (Kumra et al. 2020) as in `drake_grasp/nets/grconvnet.py`;
{weights.name} is a state_dict ({size_mb:.1f} MB), its config is in {weights.with_suffix('.json').name}.
Load with `drake_grasp.nets.grconvnet.load_model`.

## Data
Synthetic RGB-D scenes rendered by this project (no Cornell, no downloaded weights): 1-3 objects
(the five catalogue objects at 0.85/1/1.15 scale and procedural shapes in eight categories),
camera 0.32-0.45 m away, tilted 0-40 degrees, RealSense-like depth noise; ground truth:
{meta.get('ground_truth', GROUND_TRUTH)}.

{data_commands}

## Training
{training}

Adam with cosine decay, batch 8, bfloat16 autocast on the CPU, random rotation and 0.7-1.0 zoom;
best epoch {meta.get('best_epoch')} of {meta.get('epochs_run')}, chosen by
{meta.get('selection', 'accuracy on the held-out image-wise set itself (so that figure is slightly optimistic)')}.
Input: 224x224 crop around the workspace-centre pixel; depth clip((d - median) / {cfg['depth_scale']}, -1, 1),
RGB in [0, 1] minus its mean; width map = width_px / {cfg['width_norm']:g}.

| epoch | loss | validation accuracy | minutes |
|---|---|---|---|
{rows}

## Held-out metrics (Cornell metric: top-1, IoU > 0.25, angle within 30 degrees; never augmented)
| split | accuracy | images |
|---|---|---|
| image-wise (held-out scenes of seen shapes) | {pct(meta.get('image_wise_accuracy'))} | {meta.get('image_wise_images')} |
| object-wise (scenes of shapes never seen in training) | {pct(meta.get('object_wise_accuracy'))} | {meta.get('object_wise_images')} |

Re-measure: `drake-grasp eval grconvnet --data data/grconvnet --weights {weights} --json`
(scenes whose crop holds no ground-truth rectangle are not counted).
{earlier}{notes}"""
    card = weights.with_suffix(".md")
    card.write_text(text)
    return card


def _collection(data_dir) -> dict:
    from drake_grasp.datasets.visuomotor import read_collection

    try:
        return read_collection(Path(data_dir) / "collection.json")
    except (OSError, ValueError):  # a card is still written; it names the data by its folder then
        return {}


COSTTOGO_DATA_COMMAND = "drake-grasp dataset visuomotor --out data/visuomotor --images 102400 --seed 0"


def _words(v) -> str:
    """A collection's weights (one file or several, or their hashes) as command-line words."""
    return " ".join(map(str, v)) if isinstance(v, list) else str(v)


def _hard(collection: dict) -> str:
    n = collection.get("hard_offsets", 0)
    return (f" by {collection.get('ensemble', 'max')}" if isinstance(collection.get("weights"), list) else "") + (
        f"; {n} of each image's offsets the driving network's lowest predicted" if n else "")


def write_costtogo_card(weights, data_command: str = COSTTOGO_DATA_COMMAND) -> Path:
    """models/X.md from X.json; `data_command` names the data where its folder has no collection.json."""
    from drake_grasp.datasets.visuomotor import OFFLINE_KIND

    weights = Path(weights)
    if weights.is_absolute() and weights.is_relative_to(Path.cwd()):
        weights = weights.relative_to(Path.cwd())  # the card names it as a command run here would
    meta = json.loads(weights.with_suffix(".json").read_text())
    cfg = meta["config"]
    size_mb = weights.stat().st_size / 1e6
    rows = "\n".join(f"| {h['epoch']} | {100 * h['train_l1_m']:.2f} | {100 * h['val_l1_m']:.2f} | {h['minutes']:.1f} |"
                     for h in meta.get("history", []))

    def cm(d):
        return "n/a" if not d or d.get("l1_m") is None else f"{100 * d['l1_m']:.2f} cm"

    def pct(d):
        return "n/a" if not d or d.get("best_offset_within_1cm") is None else f"{100 * d['best_offset_within_1cm']:.1f} %"

    img, obj = meta.get("image_wise", {}), meta.get("object_wise", {})
    onpolicy_data, onpolicy_rows, init = "", "", ""
    data_command = _collection(meta.get("data", "")).get("command") or data_command
    for e in meta.get("extra_data", []):
        c = _collection(e["data"])
        d = e.get("held_out") or e.get("on_policy") or {}
        if c.get("kind") == OFFLINE_KIND:
            onpolicy_data += f"""
Plus the training images (seen shapes, not held out) of {c['images']} more generated the same way:

    {c['command']}
"""
            onpolicy_rows += (f"| image-wise ({e['data']}, held-out scenes of seen shapes) | {cm(d)} | {pct(d)} | "
                              f"{d.get('images')} |\n")
            continue
        onpolicy_data += f"""
Plus {e['images']} on-policy images (a DAgger round, `drake_grasp/datasets/visuomotor_onpolicy.py`): every
image the closed loop (ctr) was given in {c.get('trials', '?')} physics approaches on scenes of training shapes
(clutter, clutter-moving, single; motion noise on half), the loop driven by the weights of
sha256 {_words(c.get('weights_sha256', '?'))}{_hard(c)}, labelled from the actual hand pose:

    drake-grasp dataset visuomotor --on-policy --weights {_words(c.get('weights', '?'))} --trials {c.get('trials', '?')} --seed {c.get('seed', '?')} --out {e['data']}
"""
        onpolicy_rows += (f"| on-policy (held-out closed-loop trials, {e['data']}) | {cm(d)} | {pct(d)} | "
                          f"{d.get('images')} |\n")
    if meta.get("init"):
        init = (f"Continued from {meta['init']} (see its card), on its data"
                + (" and the on-policy images" if meta.get("extra_data") else "") + ": ")
    freq = cfg.get("offset_frequencies", 0)
    fourier = (f" (encoded with {freq} Fourier frequencies per axis, `offset_features`)" if freq else "")
    if cfg.get("offset_gate"):
        fourier += (", the first layer's offset weights set per image by a gate linear in its image part "
                    "(`offset_gate`, `CostToGoNet.head`)")
    metric = {1: "1: position + 0.03 m/rad x yaw", 2: "2: across the grasp's closing axis + 0.5 x along it + "
              "0.05 m/rad x yaw"}.get(meta.get("metric_version", 1), str(meta.get("metric_version")))
    metric += ", yaw modulo 180 degrees"
    from drake_grasp.grasping.costtogo import METRIC_VERSION

    old_labels = ("" if meta.get("metric_version", 1) == METRIC_VERSION else
                  f"\nIts labels are of cost metric version {meta.get('metric_version', 1)}; the command above now writes "
                  f"version {METRIC_VERSION} (metric 1 is the code of commit 88dd695 and before).\n")
    text = f"""# {weights.name}: CostToGoNet (visuomotor cost-to-go)

Two convolutional ({cfg['conv1']} and {cfg['conv2']} 5x5 filters, ReLU, 2x2 max-pooling) and two fully
connected layers ({cfg['hidden']} hidden units, then 1) as in `drake_grasp/nets/costtogo.py`; input a
64x64 depth image and a hand-frame grasp offset (x, y, θ){fourier}, output the distance (m) from the pose it
leads to, to the closest true grasp (`drake_grasp/grasping/costtogo.py`, cost metric version
{metric}). {weights.name} is a state_dict ({size_mb:.1f} MB), its config is in
{weights.with_suffix('.json').name}. Load with `drake_grasp.nets.costtogo.load_model`.
{chr(10) + meta['note'] + chr(10) if meta.get('note') else ''}
## Data
Simulated 64x64 wrist depth images only (RealSense-like noise), {meta.get('images')} images with 10
labelled offsets each: 1 object or clutter of 2-6 (the five catalogue objects at three scales and
procedural shapes in eight categories), camera 12-42 cm above an object; labels from antipodal grasps
on the complete geometry, executable straight down.

    {data_command}
{old_labels}{onpolicy_data}
## Training
    {meta.get('command', '(command not recorded)')}

{init}L1 loss, Adam (lr {meta.get('lr')}, batch {meta.get('batch_size')} images x 10 offsets) with cosine decay
over {meta.get('epochs')} epochs, mirror augmentation (image and offsets mirrored together); best
epoch {meta.get('best_epoch')} by L1 on a validation slice (5 %) of the training images.

| epoch | train L1 (cm) | validation L1 (cm) | minutes |
|---|---|---|---|
{rows}

## Held-out metrics (never trained on)
| split | L1 of the predicted cost | lowest-predicted offset within 1 cm of the best | images |
|---|---|---|---|
| image-wise (held-out scenes of seen shapes) | {cm(img)} | {pct(img)} | {img.get('images')} |
| object-wise (scenes of shapes never seen in training) | {cm(obj)} | {pct(obj)} | {obj.get('images')} |
{onpolicy_rows}
Re-measure: `drake-grasp eval visuomotor --data data/visuomotor --weights {weights} --json`
"""
    card = weights.with_suffix(".md")
    card.write_text(text)
    return card
