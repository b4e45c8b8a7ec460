"""Migrates the visuomotor campaign configs of a results store to the typed form.

    python -m drake_grasp.visuomotor.migrate STORE [--dry-run]

Campaigns before the typed config recorded a hand-kept list of keys, each written only when it
differed from an old default (`preshape_half_open`, `close_speed_m_s`, `network: {weights_sha256,
ensemble, view_spread, policy_version}`, `controller_version`, `scene_version`, `metric_version`,
...). Each is rewritten as the identity a campaign of the same config gets today
(`config.campaign_identity`): the config those keys describe, every other field at the value the
code of the recorded versions used (today's defaults), and the recorded versions. So a resume of a
stored campaign with the same options is recognised as the same campaign. The trial records are
never touched. A config of a variant since deleted (the veto, the stop check, the views' spread, the
smoothed phases, the stop's centring, the fingers' clearance) cannot be expressed: it is left as it
is and reported (no campaign of today's code can match it anyway).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sqlite3
import sys
from pathlib import Path

from drake_grasp.visuomotor.config import (
    IDENTITY_FORMAT, NETWORK_METHODS, POLICY_VERSION, ControllerConfig, PolicyConfig, VisuomotorConfig, campaign_identity,
)

# keys of the deleted variants (written only when they were on)
DELETED_KEYS = ("smooth_phases", "stop_centring_m", "finger_clearance_m")
DELETED_NETWORK_KEYS = ("veto_cost", "stop_checks", "stop_veto")


class MigrationError(ValueError):
    pass


def is_typed(config: dict) -> bool:
    return config.get("format") == IDENTITY_FORMAT


def migrate_config(old: dict) -> dict:
    """The typed identity of an old-style campaign config; a typed one is returned as it is. Raises
    MigrationError for a config of a deleted variant."""
    if is_typed(old):
        return old
    on = [k for k in DELETED_KEYS if k in old]
    net = old.get("network") or {}
    on += [f"network.{k}" for k in DELETED_NETWORK_KEYS if k in net]
    if net.get("view_spread", 0.0):
        on.append(f"network.view_spread {net['view_spread']}")
    if on:
        raise MigrationError(f"a deleted variant was on: {', '.join(on)}")
    preshape = old.get("preshape_half_open")  # absent: fully open (controller version 2)
    if preshape is None:
        controller = ControllerConfig(preshape="open")
    elif preshape == "adaptive":
        controller = ControllerConfig(preshape="adaptive")
    else:
        controller = ControllerConfig(preshape="fixed", preshape_fixed_m=float(preshape))
    controller = dataclasses.replace(controller, close_speed_m_s=float(old.get("close_speed_m_s") or 0.0))  # absent: a step
    method = old["method"]
    shas = None
    policy = PolicyConfig()
    if method in NETWORK_METHODS:
        recorded = net["weights_sha256"]
        shas = [recorded] if isinstance(recorded, str) else list(recorded)
        # several networks without the key combined by the mean (the rule before "max" was recorded)
        if len(shas) > 1:
            policy = PolicyConfig(ensemble=net.get("ensemble", "mean"))
    policy_version = net.get("policy_version", old.get("policy_version"))
    versions = {"controller": old.get("controller_version"), "policy": policy_version,
                "scene": old.get("scene_version"), "metric": old.get("metric_version", 1)}
    if method == "gpd" and policy_version is None:
        # gpd's config named no policy version (its one-shot choice has none); the typed identity
        # records every version for every method
        versions["policy"] = POLICY_VERSION
    config = VisuomotorConfig(scenario=old["scenario"], method=method, iterations=old["iterations"],
                              motion_noise=old["motion_noise"], controller=controller, policy=policy)
    return campaign_identity(config, old.get("trial0_seed"), shas, versions)


def migrate_store(store_dir, dry_run: bool = False) -> list[tuple[str, str]]:
    """Rewrites the visuomotor campaign configs of STORE/results.sqlite in the typed form (in one
    transaction); returns (campaign, what happened) for each: "migrated", "already typed", or
    "kept: <why>"."""
    path = Path(store_dir) / "results.sqlite"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no results database")
    db = sqlite3.connect(str(path))
    report = []
    try:
        rows = db.execute("SELECT campaign, config FROM campaigns WHERE campaign LIKE 'visuomotor/%' "
                          "ORDER BY created_at").fetchall()
        with db:
            for campaign, text in rows:
                old = json.loads(text)
                if is_typed(old):
                    report.append((campaign, "already typed"))
                    continue
                try:
                    new = migrate_config(old)
                except MigrationError as e:
                    report.append((campaign, f"kept: {e}"))
                    continue
                if not dry_run:
                    db.execute("UPDATE campaigns SET config = ? WHERE campaign = ?",
                               (json.dumps(new, sort_keys=True), campaign))
                report.append((campaign, "migrated"))
    finally:
        db.close()
    return report


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store", help="a results folder (its results.sqlite)")
    ap.add_argument("--dry-run", action="store_true", help="say what would change, change nothing")
    args = ap.parse_args(argv)
    try:
        report = migrate_store(args.store, args.dry_run)
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for campaign, what in report:
        print(f"{campaign}: {what}")
    n = sum(what == "migrated" for _, what in report)
    print(f"{n} of {len(report)} visuomotor campaigns {'would be ' if args.dry_run else ''}migrated")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
