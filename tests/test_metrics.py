"""Metric functions against hand-computed tables (definitions 2.4-2.7) and Wilson intervals."""

import pytest

from drake_grasp.niryo.metrics import by_gdp, group_rates, summarise, wilson


def rec(obj, pose, success, completed, gdp="perpendicular", failure=None, inf=None):
    return {"object": obj, "pose": pose, "gdp": gdp, "success": success, "completed": completed,
            "failure": failure if failure else (None if completed else ("missed" if not success else "dropped_in_stability")),
            "inference_ms": inf, "pose_generation_ms": None}


def test_wilson_known_values():
    lo, hi = wilson(7, 7)
    assert hi == 1.0 and lo == pytest.approx(0.6457, abs=1e-3)
    lo, hi = wilson(0, 7)
    assert lo == 0.0 and hi == pytest.approx(0.3543, abs=1e-3)
    lo, hi = wilson(5, 10)
    assert (lo + hi) / 2 == pytest.approx(0.5) and lo == pytest.approx(0.2366, abs=1e-3)
    assert wilson(0, 0) == (None, None)


def test_gsr_cr_and_means_by_hand():
    # cube/flat: 7 trials, 6 grasped, 3 completed -> GSR 6/7, CR 3/6
    # sphere/centre: 7 trials, 0 grasped -> GSR 0, CR undefined (left out of the Mean CR)
    # drill/standing: 7 trials, 7 grasped, 7 completed
    rs = [rec("cube", "flat", i < 6, i < 3) for i in range(7)]
    rs += [rec("sphere", "centre", False, False) for _ in range(7)]
    rs += [rec("drill", "standing", True, True) for _ in range(7)]
    g = group_rates(rs)
    assert g["cube/flat"]["gsr"]["rate"] == pytest.approx(6 / 7)
    assert g["cube/flat"]["cr"]["rate"] == pytest.approx(0.5)
    assert g["sphere/centre"]["gsr"]["rate"] == 0.0 and g["sphere/centre"]["cr"]["rate"] is None
    s = summarise(rs)
    assert s["mean_gsr"] == pytest.approx(100 * (6 / 7 + 0 + 1) / 3)
    assert s["mean_cr"] == pytest.approx(100 * (0.5 + 1.0) / 2)
    assert s["cr_undefined_groups"] == 1
    assert s["failures"] == {"missed": 8, "dropped_in_stability": 3}
    lo, hi = s["mean_gsr_ci95"]
    assert lo < 100 * 13 / 21 < hi


def test_all_failures_have_no_cr_at_all():
    s = summarise([rec("cube", "flat", False, False) for _ in range(3)])
    assert s["mean_gsr"] == 0.0 and s["mean_cr"] is None and s["pooled_cr_ci95"] == [None, None]


def test_by_gdp_and_timings():
    rs = [rec("cube", "flat", True, True, "perpendicular", inf=10.0), rec("cube", "flat", False, False, "left", inf=30.0)]
    per = by_gdp(rs)
    assert per["perpendicular"]["mean_gsr"] == 100.0 and per["left"]["mean_gsr"] == 0.0
    t = summarise(rs)["inference_ms"]
    assert t["mean"] == 20.0 and t["n"] == 2 and 20.0 < t["p95"] <= 30.0


def test_per_scene_agreement():
    # cube/flat/perpendicular: all completed (agrees); cube/flat/left: completed + slipped (differs);
    # sphere/centre/perpendicular: all missed (agrees: a failure repeated is agreement too)
    rs = [rec("cube", "flat", True, True) for _ in range(3)]
    rs += [rec("cube", "flat", True, True, "left"), rec("cube", "flat", True, False, "left", failure="slipped_on_lift")]
    rs += [rec("sphere", "centre", False, False) for _ in range(2)]
    a = summarise(rs)["agreement"]
    assert a["cells"] == 3 and a["agreeing"] == 2 and a["fraction"] == pytest.approx(2 / 3)
    assert a["mixed"] == {"cube/flat/left": {"completed": 1, "slipped_on_lift": 1}}
    assert by_gdp(rs)["perpendicular"]["agreement"]["fraction"] == 1.0
    assert summarise([])["agreement"] == {"cells": 0, "agreeing": 0, "fraction": None, "mixed": {}}


def test_detector_table_lists_each_object_and_the_per_object_mean(tmp_path):
    """tables/detectors.md: per-object GSR and CR on the shared trials, the pooled row, and the
    mean over objects of the per-object GSR (each object counts once, whatever its trial count)."""
    from drake_grasp.core.store import ResultsStore
    from drake_grasp.niryo.detector_report import detector_table

    st = ResultsStore(tmp_path / "results.sqlite")
    outcomes = {"niryo": {"a": [1, 1, 1, 1], "b": [1, 0]}, "niryo/geometric": {"a": [1, 0, 0, 0], "b": [1, 1]}}
    for campaign, per in outcomes.items():
        st.register(campaign, {})
        for obj, wins in per.items():
            for i, w in enumerate(wins):
                key = f"{obj}/0/perpendicular/{i}"
                st.add(campaign, key, {}, {"key": key, "object": obj, "success": bool(w), "completed": bool(w)})
    st.close()
    data = detector_table(tmp_path)
    assert data["per_object_mean_gsr"] == {"grconvnet": 75.0, "geometric": 62.5}
    lines = (tmp_path / "tables" / "detectors.md").read_text().splitlines()
    assert lines[-1] == "| **per-object mean** | 75.0 % | — | 62.5 % | — |"
    assert lines[-2].startswith("| **all** | 83 % ") and "(5/6)" in lines[-2] and "(3/6)" in lines[-2]
