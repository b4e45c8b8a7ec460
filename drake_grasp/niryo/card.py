"""The GR-ConvNet model card: written from the metadata that training saved next to the weights, so every figure
in a card comes from the run that produced the weights."""

from __future__ import annotations

import json
from pathlib import Path

from drake_grasp.core.training import sittings

DATA_COMMAND = "drake-grasp dataset grconvnet --out data/grconvnet --scenes 3500 --seed 0"


GROUND_TRUTH = ("every antipodal grasp on the complete geometry (3000 surface samples per object) "
                "that a gripper approaching straight down or along the viewing ray executes with its "
                "fingers clear of the table and the other objects")


def ground_truth_of(info: dict | None) -> str:
    """The labels a GR-ConvNet folder was written with, from its dataset.json (`info`; None for a
    folder without one), as the card says them: GROUND_TRUTH, and for `--holds` data that only the
    grasps that held in the gripper-only test are kept (niryo.holds.HoldDrops), naming the tables."""
    holds = (info or {}).get("holds")
    if not holds:
        return GROUND_TRUTH
    return (f"{GROUND_TRUTH}, less every downward candidate that did not hold in its hold table (close, "
            f"lift and the stability sweep in a gripper-only physics scene; {holds.get('dir')}, "
            f"{holds.get('tables')} tables, SHA-256 {str(holds.get('sha256', ''))[:8]}...); a rectangle "
            "executable along the viewing ray only is kept unchecked")


def _out_of(command: str) -> str:
    """The --out folder a dataset command writes (the key a folder's lines are merged by)."""
    parts = command.split()
    return parts[parts.index("--out") + 1] if "--out" in parts[:-1] else command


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
    # the main folders (a round may name its own --data) and the training-only ones, one line per
    # folder: a later record of the same folder (e.g. its command with --objects) replaces an earlier
    first = data_command if rounds else (meta.get("data_command") or data_command)
    mains = [first] + [r["data_command"] for r in (rounds or []) if r.get("data_command")]
    extras = [e for r in (rounds or []) for e in r.get("extra_data", [])] + list(meta.get("extra_data") or [])
    mains = {_out_of(c): f"    {c}" for c in mains}
    extra_lines = {e["path"]: f"    {e.get('command') or e['path']}   # training only: its {e['images']} seen-shape images"
                   for e in extras if e["path"] not in mains}  # a later record of a folder replaces an earlier
    data_commands = "\n".join([*mains.values(), *extra_lines.values()])
    # as recorded; before weights recorded it: bfloat16 autocast unless the command says --fp32.
    # Rounds that differ are named
    def precision_of(r):
        return r.get("precision") or ("float32" if "--fp32" in r.get("command", "").split() else "bfloat16 autocast")

    kinds = [precision_of(r) for r in rounds] if rounds else [precision_of(meta)]
    precision = kinds[0] if len(set(kinds)) == 1 else ", ".join(
        f"{k} (round {', '.join(str(i) for i, x in enumerate(kinds, 1) if x == k)})" for k in dict.fromkeys(kinds))
    resumed = sittings(meta)
    resumed = f" the last round {resumed};" if resumed else ""
    notes = "".join(f"- {n}\n" for n in meta.get("notes", []))
    notes = f"\n## Status and caveats\n{notes}" if notes else ""
    text = f"""# {weights.name}: GR-ConvNet, C = {cfg['channels']}, {cfg['modality'].upper()}

Generative residual grasp network (Kumra et al. 2020) as in `drake_grasp/niryo/grconvnet.py`;
{weights.name} is a state_dict ({size_mb:.1f} MB), its config is in {weights.with_suffix('.json').name}.
Load with `drake_grasp.niryo.grconvnet.load_model`.

## Data
Synthetic RGB-D scenes rendered by this project (no Cornell, no downloaded weights): 1-3 objects
(the five catalogue objects at 0.85/1/1.15 scale and procedural shapes in eight categories),
camera 0.32-0.45 m away, tilted 0-40 degrees, RealSense-like depth noise; ground truth:
{meta.get('ground_truth', GROUND_TRUTH)}.

{data_commands}

## Training
{training}

Adam with cosine decay, batch 8, {precision} on the CPU, random rotation and 0.7-1.0 zoom;{resumed}
best epoch {meta.get('best_epoch')} of {meta.get('epochs_run')}, chosen by
{meta.get('selection', 'accuracy on the held-out image-wise set itself (so that figure is slightly optimistic)')}.
Input: 224x224 crop around the workspace-centre pixel; depth clip((d - median) / {cfg['depth_scale']}, -1, 1),
RGB in [0, 1] minus its mean; width map = width_px / {cfg['width_norm']:g}.

| epoch | loss | validation accuracy | minutes |
|---|---|---|---|
{rows}

## Held-out metrics (Cornell metric: top-1, IoU > 0.25, angle within 30 degrees; never augmented; peaks ranked by {meta.get('ranking', 'quality')})
| split | accuracy | images |
|---|---|---|
| image-wise (held-out scenes of seen shapes) | {pct(meta.get('image_wise_accuracy'))} | {meta.get('image_wise_images')} |
| object-wise (scenes of shapes never seen in training) | {pct(meta.get('object_wise_accuracy'))} | {meta.get('object_wise_images')} |

Re-measure: `drake-grasp eval grconvnet --data {meta.get('data') or 'data/grconvnet'} --weights {weights} --json`
(scenes whose crop holds no ground-truth rectangle are not counted).
{earlier}{notes}"""
    card = weights.with_suffix(".md")
    card.write_text(text)
    return card
