"""What the replay tools share: which stored campaign and trials, run with which weights and config.

A replay reruns stored trials from their seeds under the stored campaign's config (its typed
identity: `python -m drake_grasp.visuomotor.migrate` rewrites older stores), so a trial replayed
unchanged is the stored trial, and a replay with one field changed differs from it by that only.
"""

from __future__ import annotations

import argparse
import json
import sqlite3
import sys

from drake_grasp.core.paths import CANONICAL_VISUOMOTOR_STORE
from drake_grasp.core.store import ResultsStore
from drake_grasp.core.weights import weights_sha256
from drake_grasp.visuomotor.config import VisuomotorConfig, config_of_identity, with_overrides
from drake_grasp.visuomotor.migrate import is_typed
from drake_grasp.visuomotor.trial import SCENARIOS, campaign_name, specs_of, stored_campaign_weights


def stored_trials(store, scenario: str, motion_noise: bool, which: str, method: str = "ctr") -> tuple[list[int], dict]:
    """The trial numbers `which` names ('failed', 'succeeded' or 'all' of the stored campaign; or a
    comma-separated list) and the stored records by trial number."""
    camp = campaign_name(scenario, method, motion_noise)
    with sqlite3.connect(f"{store}/results.sqlite") as con:
        recs = {r["trial"]: r for r in (json.loads(x[0]) for x in
                                         con.execute("select record from trials where campaign=?", (camp,)))}
    if which not in ("failed", "succeeded", "all"):
        return [int(t) for t in which.split(",")], recs
    if not recs:
        raise SystemExit(f"error: no trials of campaign {camp!r} in {store}/results.sqlite")
    keep = {"failed": lambda r: not r.get("success"), "succeeded": lambda r: bool(r.get("success")),
            "all": lambda r: True}[which]
    return sorted(t for t, r in recs.items() if keep(r)), recs


def replay_parser(doc: str, store: str = str(CANONICAL_VISUOMOTOR_STORE)) -> argparse.ArgumentParser:
    """The arguments of a tool that reruns stored trials: which campaign, which trials, the
    network(s) and the workers. --store defaults to the default pair's canonical store."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--scenario", default="clutter", choices=SCENARIOS)
    ap.add_argument("--motion-noise", action="store_true")
    ap.add_argument("--trials", default="failed", help="'failed', 'succeeded', 'all' or a comma-separated list of "
                    "trial numbers")
    ap.add_argument("--store", default=store, help="where the campaign is stored")
    ap.add_argument("--weights", nargs="+", default=None,
                    help="the network(s) driving the loop (default: those in models/ that drove the stored "
                         "campaign, by the SHA-256s its config records)")
    ap.add_argument("--workers", type=int, default=2)
    return ap


def replay_weights(args, method: str = "ctr") -> list[str] | None:
    """The weights a replay of `args.store`'s campaign runs with: --weights, or (none given) those
    that drove the stored campaign. Other weights than the stored ones change the approach, so the
    replay is not the stored trials': said on stderr."""
    camp = campaign_name(args.scenario, method, args.motion_noise)
    try:
        stored = stored_campaign_weights(args.store, camp)
    except ValueError as e:
        if args.weights:
            return args.weights
        raise SystemExit(f"error: {e}") from None
    if not args.weights:
        return stored
    if stored is not None and [weights_sha256(w) for w in args.weights] != [weights_sha256(w) for w in stored]:
        sys.stderr.write(f"note: {camp} in {args.store} was driven by {', '.join(stored)}; with --weights "
                         f"{' '.join(args.weights)} the approach differs, so these are not the stored trials\n")
    return args.weights


def stored_config(store, scenario: str, method: str, motion_noise: bool, weights=None) -> VisuomotorConfig:
    """The config of the stored campaign (typed identity; the default config where the store holds
    none, or an untyped one: said on stderr), with `weights`, for the 400 trials of seed 0."""
    camp = campaign_name(scenario, method, motion_noise)
    store_ = ResultsStore(f"{store}/results.sqlite")
    try:
        identity = store_.config(camp)
    finally:
        store_.close()
    if identity is None or not is_typed(identity):
        sys.stderr.write(f"note: {camp} in {store} has no typed config (migrate the store); replaying it with the "
                         "default config\n")
        return VisuomotorConfig(scenario=scenario, method=method, motion_noise=motion_noise,
                                weights=tuple(weights or ()))
    return config_of_identity(identity, weights or ())


def replay_specs(args, method: str = "ctr", overrides: dict | None = None):
    """The stored campaign's 400 specs, run with `replay_weights` and the config `overrides`
    (dotted field names)."""
    weights = replay_weights(args, method)
    config = stored_config(args.store, args.scenario, method, args.motion_noise, weights)
    return specs_of(with_overrides(config, overrides or {}))
