"""Campaigns: seeded specs, the results store, resume after a crash, plots, and two real trials."""

import json
import sqlite3

import pytest

from drake_grasp.niryo import protocol as campaign
from drake_grasp.niryo.protocol import niryo_specs, run_campaign
from drake_grasp.niryo.report import make_report
from drake_grasp.core.store import ResultsStore, StoreError


def test_specs_cover_the_protocol_and_seeds_depend_only_on_the_key():
    specs = niryo_specs(["cube", "drill"], 3, ["perpendicular", "right", "left"], 7, seed=1)
    assert len(specs) == 2 * 3 * 3 * 7
    again = {s.key: s.seed for s in niryo_specs(["drill"], 3, ["left"], 7, seed=1)}
    assert all(s.seed == again[s.key] for s in specs if s.key in again)
    assert len({s.seed for s in specs}) == len(specs)
    assert {s.key: s.seed for s in niryo_specs(["cube"], 1, ["left"], 2, seed=2)} != \
           {s.key: s.seed for s in niryo_specs(["cube"], 1, ["left"], 2, seed=1)}


def fake_trial(spec):
    """Stands in for the physics in store/resume tests: a deterministic function of the spec."""
    ok = spec.seed % 3 != 0
    return {"key": spec.key, "object": spec.object, "pose": f"p{spec.pose}", "pose_index": spec.pose, "gdp": spec.gdp,
            "trial": spec.trial, "seed": spec.seed, "success": ok, "completed": ok and spec.seed % 2 == 0,
            "failure": None if ok and spec.seed % 2 == 0 else ("missed" if not ok else "dropped_in_stability"),
            "inference_ms": 20.0, "pose_generation_ms": 60.0}


class Crash(Exception):
    pass


def test_resume_after_a_crash_gives_the_uninterrupted_trial_set(tmp_path, monkeypatch):
    specs = niryo_specs(["cube", "sphere"], 2, ["perpendicular", "left"], 2, seed=4)
    monkeypatch.setattr(campaign, "run_spec", lambda s: (vars(s), fake_trial(s)))
    full = run_campaign(specs, tmp_path / "full", workers=0, progress=False)

    calls = {"n": 0}

    def crashing(s):
        calls["n"] += 1
        if calls["n"] == 6:
            raise Crash("simulated crash mid-campaign")
        return vars(s), fake_trial(s)

    monkeypatch.setattr(campaign, "run_spec", crashing)
    with pytest.raises(Crash):
        run_campaign(specs, tmp_path / "crashed", workers=0, progress=False)
    # every finished trial is in the database
    assert len(ResultsStore(tmp_path / "crashed" / "results.sqlite").done_keys("niryo")) == 5
    # a plain rerun refuses to clobber; --resume finishes the rest only
    with pytest.raises(StoreError, match="--resume"):
        run_campaign(specs, tmp_path / "crashed", workers=0, progress=False)
    calls["n"] = -100
    resumed = run_campaign(specs, tmp_path / "crashed", workers=0, resume=True, progress=False)
    assert sorted(json.dumps(r, sort_keys=True) for r in resumed) == sorted(json.dumps(r, sort_keys=True) for r in full)
    # plots and tables from the database
    rep = make_report(tmp_path / "crashed")
    assert len(rep["plots"]) == 4
    for p in rep["plots"]:
        assert (tmp_path / "crashed" / "plots").exists() and __import__("os").path.getsize(p) > 5000
    md = (tmp_path / "crashed" / "tables" / "report.md").read_text()
    assert "Table 1: perpendicular" in md and "83 %" in md and "Table 3" in md
    assert "## Per-scene agreement" in md and "| perpendicular | 4 |" in md
    # the trials' variation and calibration fallback are part of the campaign's configuration
    cfg = ResultsStore(tmp_path / "crashed" / "results.sqlite").config("niryo")
    assert cfg["trial"]["variation"] == {"placement_m": 0.01, "placement_deg": 10.0, "arm_repeatability_m": 0.0005}


def test_store_rejects_a_changed_configuration(tmp_path):
    st = ResultsStore(tmp_path / "r.sqlite")
    st.register("niryo", {"trials": 7})
    with pytest.raises(StoreError, match="another configuration: trials: 7 -> 3"):
        st.register("niryo", {"trials": 3})
    st.register("niryo", {"trials": 9}, growable=("trials",))  # a campaign may grow
    assert st.config("niryo") == {"trials": 9}
    (tmp_path / "bad.sqlite").write_text("not a database")
    with pytest.raises(StoreError, match="not a usable"):
        ResultsStore(tmp_path / "bad.sqlite")


@pytest.mark.slow
def test_two_real_trials_end_to_end(tmp_path):
    specs = niryo_specs(["cube"], 1, ["perpendicular", "left"], 1, seed=0)
    records = run_campaign(specs, tmp_path / "run", workers=1, images=True, progress=False)
    assert {r["gdp"] for r in records} == {"perpendicular", "left"}
    for r in records:
        assert r["failure"] is None or r["failure"] in (
            "marker_not_found", "no_grasp_detected", "no_ik_feasible_grasp", "missed", "slipped_on_lift",
            "dropped_in_stability", "timeout"), r["failure"]
        assert r["inference_ms"] > 0 and r["pose_generation_ms"] > r["inference_ms"]
    perp = next(r for r in records if r["gdp"] == "perpendicular")
    assert perp["success"], perp
    assert (tmp_path / "run" / "images").is_dir()
    rows = sqlite3.connect(tmp_path / "run" / "results.sqlite").execute("SELECT COUNT(*) FROM trials").fetchone()
    assert rows[0] == 2


