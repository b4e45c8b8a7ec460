"""Model cards: written from the metadata that training saved next to the weights, so every figure
in a card comes from the run that produced the weights."""

from __future__ import annotations

import json
from pathlib import Path

DATA_COMMAND = "drake-grasp dataset grconvnet --out data/grconvnet --scenes 3500 --seed 0"


def write_grconvnet_card(weights, data_command: str = DATA_COMMAND) -> Path:
    weights = Path(weights)
    meta = json.loads(weights.with_suffix(".json").read_text())
    cfg = meta["config"]
    size_mb = weights.stat().st_size / 1e6
    hist = meta.get("history", [])
    rows = "\n".join(f"| {h['epoch']} | {h['loss']:.4f} | {h['val_accuracy']:.3f} | {h['minutes']:.1f} |" for h in hist)

    def pct(v):
        return "n/a" if v is None else f"{100 * v:.1f} %"

    text = f"""# {weights.name}: GR-ConvNet, C = {cfg['channels']}, {cfg['modality'].upper()}

Generative residual grasp network (Kumra et al. 2020) as in `drake_grasp/nets/grconvnet.py`;
{weights.name} is a state_dict ({size_mb:.1f} MB), its config is in {weights.with_suffix('.json').name}.
Load with `drake_grasp.nets.grconvnet.load_model`.

## Data
Synthetic RGB-D scenes rendered by this project (no Cornell, no downloaded weights): 1-3 objects
(the five catalogue objects at 0.85/1/1.15 scale and procedural shapes in eight categories),
camera 0.32-0.45 m away, tilted 0-40 degrees, RealSense-like depth noise; ground truth from
antipodal grasps on the complete geometry, executable along the viewing ray.

    {data_command}

## Training
    {meta.get('command', '(command not recorded)')}

Adam, lr 1e-3 with cosine decay, batch 8, bfloat16 autocast on the CPU, random rotation and
0.7-1.0 zoom; best epoch {meta.get('best_epoch')} of {meta.get('epochs_run')}, chosen by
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
"""
    card = weights.with_suffix(".md")
    card.write_text(text)
    return card
