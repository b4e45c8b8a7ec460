"""The cost-to-go model cards: written from the metadata that training saved next to the weights, so every figure
in a card comes from the run that produced the weights."""

from __future__ import annotations

import json
from pathlib import Path

from drake_grasp.core.training import sittings
from drake_grasp.visuomotor.cost import METRIC_VERSION
from drake_grasp.visuomotor.dataset import OFFLINE_KIND, read_collection


def _collection(data_dir) -> dict:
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
    # what training recorded of the folders; older weights' JSONs have none: their folders are read
    collection = meta.get("data_collection") or _collection(meta.get("data", ""))
    data_command = collection.get("command") or data_command
    holds = collection.get("holds")
    truth = "on the complete geometry, executable straight down" + (
        f", and kept only where the grasp held in the gripper-only physics test (`core.holds`: close, lift, the "
        f"±140° turn), at the {holds['height']} height ({holds['tables']} hold tables in {holds['dir']}, sha256 "
        f"{holds['sha256'][:16]})" if holds else "")
    for e in meta.get("extra_data", []):
        c = e.get("collection") or _collection(e["data"])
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
Plus {e['images']} on-policy images (a DAgger round, `drake_grasp/visuomotor/onpolicy.py`): every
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

    old_labels = ("" if meta.get("metric_version", 1) == METRIC_VERSION else
                  f"\nIts labels are of cost metric version {meta.get('metric_version', 1)}; the command above now writes "
                  f"version {METRIC_VERSION} (metric 1 is the code of commit 88dd695 and before).\n")
    resumed = sittings(meta)
    resumed = f" It {resumed}." if resumed else ""
    text = f"""# {weights.name}: CostToGoNet (visuomotor cost-to-go)

Two convolutional ({cfg['conv1']} and {cfg['conv2']} 5x5 filters, ReLU, 2x2 max-pooling) and two fully
connected layers ({cfg['hidden']} hidden units, then 1) as in `drake_grasp/visuomotor/costtogo.py`; input a
64x64 depth image and a hand-frame grasp offset (x, y, θ){fourier}, output the distance (m) from the pose it
leads to, to the closest true grasp (`drake_grasp/visuomotor/cost.py`, cost metric version
{metric}). {weights.name} is a state_dict ({size_mb:.1f} MB), its config is in
{weights.with_suffix('.json').name}. Load with `drake_grasp.visuomotor.costtogo.load_model`.
{chr(10) + meta['note'] + chr(10) if meta.get('note') else ''}
## Data
Simulated 64x64 wrist depth images only (RealSense-like noise), {meta.get('images')} images with 10
labelled offsets each: 1 object or clutter of 2-6 (the five catalogue objects at three scales and
procedural shapes in eight categories), camera 12-42 cm above an object; labels from antipodal grasps
{truth}.

    {data_command}
{old_labels}{onpolicy_data}
## Training
    {meta.get('command', '(command not recorded)')}

{init}L1 loss, Adam (lr {meta.get('lr')}, batch {meta.get('batch_size')} images x 10 offsets) with cosine decay
over {meta.get('epochs')} epochs, mirror augmentation (image and offsets mirrored together); best
epoch {meta.get('best_epoch')} by L1 on a validation slice (5 %) of the training images.{resumed}

| epoch | train L1 (cm) | validation L1 (cm) | minutes |
|---|---|---|---|
{rows}

## Held-out metrics (never trained on)
| split | L1 of the predicted cost | lowest-predicted offset within 1 cm of the best | images |
|---|---|---|---|
| image-wise (held-out scenes of seen shapes) | {cm(img)} | {pct(img)} | {img.get('images')} |
| object-wise (scenes of shapes never seen in training) | {cm(obj)} | {pct(obj)} | {obj.get('images')} |
{onpolicy_rows}
Re-measure: `drake-grasp eval visuomotor --data {meta.get('data') or 'data/visuomotor'} --weights {weights} --json`
"""
    card = weights.with_suffix(".md")
    card.write_text(text)
    return card
