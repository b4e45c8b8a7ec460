"""The visuomotor typed config: YAML in and out, overrides, the campaign identity, and the migration
of the stored campaigns' old-style configs (a resume of a stored campaign with the default config is
the same campaign)."""

import json
import shutil
import sqlite3

import pytest

from drake_grasp.core.paths import CANONICAL_VISUOMOTOR_STORE, DEFAULT_COSTTOGO, DEFAULT_COSTTOGO_M2H2
from drake_grasp.visuomotor.config import (
    NETWORK_METHODS, ControllerConfig, PolicyConfig, VisuomotorConfig, dump_config, load_config, with_overrides,
)
from drake_grasp.visuomotor.migrate import MigrationError, main as migrate_main, migrate_config, migrate_store
from drake_grasp.visuomotor.trial import campaign_config, visuomotor_specs

CANONICAL = CANONICAL_VISUOMOTOR_STORE  # the default pair's table
PAIR = ["fe3b898a564f5bab", "4d935263eb50813e"]
# the files of PAIR (costtogo.pt + costtogo_m2h2.pt: the default pair the old-style configs named)
PAIR_FILES = [DEFAULT_COSTTOGO, DEFAULT_COSTTOGO_M2H2]


def old_style(scenario="clutter", method="ctr", noise=True, **extra):
    """A campaign config as the code before the typed config wrote it (controller version 3)."""
    c = {"close_speed_m_s": 0.075, "controller_version": 3, "iterations": 75, "method": method, "metric_version": 2,
         "motion_noise": noise, "preshape_half_open": "adaptive", "scenario": scenario, "scene_version": 2,
         "trial0_seed": 2765767450}
    if method in ("ctr", "reg", "reg+ctr"):
        c["network"] = {"ensemble": "max", "policy_version": 3, "view_spread": 0.0, "weights_sha256": PAIR}
    c.update(extra)
    return c


def test_yaml_round_trip_and_overrides(tmp_path):
    config = VisuomotorConfig(scenario="clutter", weights=("a.pt", "b.pt"),
                              controller=ControllerConfig(close_speed_m_s=0.04, preshape="open"))
    path = tmp_path / "study.yaml"
    dump_config(config, path)
    assert "close_speed_m_s: 0.04" in path.read_text()
    assert load_config(path) == config
    # a study file names only what it changes; flags lay over it
    study = load_config(data="controller:\n  preshape: fixed\n  preshape_fixed_m: 0.03\npolicy: {samples: 64}\n",
                        method="gpd", scenario=None)
    assert study.controller == ControllerConfig(preshape="fixed", preshape_fixed_m=0.03)
    assert study.policy == PolicyConfig(samples=64) and study.method == "gpd" and study.scenario == "single"
    assert with_overrides(study, {"controller.gain": 0.3}).controller.gain == 0.3
    with pytest.raises(ValueError, match="bogus"):
        load_config(data="controller: {bogus: 1}")
    with pytest.raises(ValueError, match="no field"):
        with_overrides(study, {"controller.bogus": 1})
    with pytest.raises(ValueError, match="preshape 'wide'"):
        visuomotor_specs("single", "gpd", 1, config=load_config(data="controller: {preshape: wide}"))
    # the specs carry the config to the trial
    spec = visuomotor_specs("single", "gpd", 1, config=study)[0]
    assert spec.controller == study.controller and spec.policy == study.policy


def test_old_configs_migrate_to_the_identity_of_the_same_config_today():
    for scenario, method, noise in (("clutter", "ctr", True), ("single", "reg+ctr", False), ("clutter", "gpd", True)):
        seed = visuomotor_specs(scenario, method, 1)[0].seed
        new = migrate_config(old_style(scenario, method, noise, trial0_seed=seed))
        weights = PAIR_FILES if method in NETWORK_METHODS else None  # the same config today, with the pair it ran
        today = campaign_config(visuomotor_specs(scenario, method, 400, motion_noise=noise, weights=weights))
        assert json.loads(json.dumps(new)) == json.loads(json.dumps(today)), (scenario, method)
        assert migrate_config(new) == new  # typed: unchanged
    # controller version 2 (no pre-shape, a step): fully open, close speed 0, the version kept
    v2 = {k: v for k, v in old_style().items() if k not in ("preshape_half_open", "close_speed_m_s")}
    new = migrate_config({**v2, "controller_version": 2})
    assert new["controller"]["preshape"] == "open" and new["controller"]["close_speed_m_s"] == 0.0
    assert new["versions"]["controller"] == 2
    # one network: its SHA-256 as a list; several without "ensemble": the mean
    one = migrate_config(old_style(network={"policy_version": 3, "view_spread": 0.0, "weights_sha256": PAIR[0]}))
    assert one["weights_sha256"] == [PAIR[0]] and one["policy"]["ensemble"] == "max"
    mean = migrate_config(old_style(network={"policy_version": 3, "view_spread": 0.0, "weights_sha256": PAIR}))
    assert mean["policy"]["ensemble"] == "mean"
    # a deleted variant cannot be expressed
    for extra in ({"smooth_phases": ["lift"]}, {"stop_centring_m": 0.015}, {"finger_clearance_m": 0.003},
                  {"network": {"policy_version": 3, "view_spread": 1.0, "weights_sha256": PAIR}},
                  {"network": {"policy_version": 3, "view_spread": 0.0, "weights_sha256": PAIR, "veto_cost": 0.02}}):
        with pytest.raises(MigrationError, match="deleted variant"):
            migrate_config(old_style(**extra))


def test_migrating_a_store_rewrites_configs_only(tmp_path, capsys):
    src = sqlite3.connect(CANONICAL / "results.sqlite")
    dst = sqlite3.connect(tmp_path / "results.sqlite")
    dst.executescript("CREATE TABLE trials (campaign TEXT NOT NULL, key TEXT NOT NULL, spec TEXT NOT NULL, "
                      "record TEXT NOT NULL, finished_at REAL NOT NULL, PRIMARY KEY (campaign, key));"
                      "CREATE TABLE campaigns (campaign TEXT PRIMARY KEY, config TEXT NOT NULL, created_at REAL NOT NULL);")
    rows = src.execute("SELECT * FROM trials WHERE campaign = 'visuomotor/single/gpd/clean' ORDER BY key LIMIT 3").fetchall()
    src.close()
    dst.executemany("INSERT INTO trials VALUES (?, ?, ?, ?, ?)", rows)
    dst.execute("INSERT INTO campaigns VALUES (?, ?, ?)",
                ("visuomotor/single/gpd/clean", json.dumps(old_style("single", "gpd", False, trial0_seed=703026581)), 1.0))
    dst.execute("INSERT INTO campaigns VALUES (?, ?, ?)",
                ("visuomotor/clutter/ctr/noise", json.dumps(old_style(stop_centring_m=0.015)), 2.0))
    dst.commit()
    dst.close()
    assert migrate_store(tmp_path, dry_run=True)[0] == ("visuomotor/single/gpd/clean", "migrated")
    assert migrate_main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "1 of 2 visuomotor campaigns migrated" in out and "kept: a deleted variant was on: stop_centring_m" in out
    db = sqlite3.connect(tmp_path / "results.sqlite")
    config = json.loads(db.execute("SELECT config FROM campaigns WHERE campaign = 'visuomotor/single/gpd/clean'").fetchone()[0])
    assert db.execute("SELECT * FROM trials ORDER BY key").fetchall() == rows  # the records as they were
    db.close()
    assert config == json.loads(json.dumps(campaign_config(visuomotor_specs("single", "gpd", 400))))
    assert migrate_store(tmp_path)[0] == ("visuomotor/single/gpd/clean", "already typed")


def test_the_canonical_stores_campaigns_are_todays_default_campaigns(tmp_path):
    """The default pair's canonical store (migrated): each stored campaign's config is the identity today's
    default config gives it, so a resume runs nothing; and the store plots as before."""
    from drake_grasp.core.store import ResultsStore, _as_stored

    store = ResultsStore(CANONICAL / "results.sqlite")
    try:
        names = [c for c in store.campaigns() if c.startswith("visuomotor/")]
        assert len(names) == 24
        for name in names:
            _, scenario, method, noise = name.split("/")
            today = campaign_config(visuomotor_specs(scenario, method, 400, motion_noise=noise == "noise"))
            assert store.config(name) == _as_stored(today), name
    finally:
        store.close()
    # a resume of one of them (in a copy) has nothing to run
    from drake_grasp.visuomotor.trial import run_campaign

    shutil.copy(CANONICAL / "results.sqlite", tmp_path / "results.sqlite")
    specs = visuomotor_specs("single", "gpd", 400)
    recs = run_campaign(specs, tmp_path, workers=1, resume=True, progress=False)
    assert len(recs) == 400


def test_the_protocol_checks_its_flags_before_any_trial_and_says_how_to_go_on(tmp_path, capsys, monkeypatch):
    from drake_grasp.core.store import Interrupted
    from drake_grasp.visuomotor import protocol

    out = tmp_path / "run"
    small = ["--trials", "1", "--scenarios", "single", "--methods", "ctr", "--noise", "off", "--out", str(out)]
    assert protocol.main(["--config", str(tmp_path / "missing.yaml")] + small) == 2
    assert capsys.readouterr().err.strip() == f"error: --config {tmp_path / 'missing.yaml'}: No such file or directory"
    assert protocol.main(["--weights", str(tmp_path / "none.pt")] + small) == 2
    assert capsys.readouterr().err.strip() == f"error: weights file not found: {tmp_path / 'none.pt'}"
    assert not out.exists()  # refused before the folder was made

    def stop(specs, out_dir, **kw):
        raise Interrupted("interrupted: ...; rerun the same command with --resume to finish",
                          stored=3, total=400, campaign="visuomotor/single/ctr/clean", out=out_dir)

    monkeypatch.setattr(protocol, "run_campaign", stop)
    assert protocol.main(small) == 130
    err = capsys.readouterr().err.strip()
    assert err == (f"interrupted: 3 of 400 trials of visuomotor/single/ctr/clean are stored in {out}; rerun the "
                   "same command to go on (finished trials and campaigns are kept)")  # the protocol has no --resume
