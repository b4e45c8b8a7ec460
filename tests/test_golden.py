"""Golden trials: a refactor or a speed-up keeps outcomes. A handful of trials of each system run
again from their stored seeds and must give the same records as before:

- Niryo: trials of the seed-0 protocol whose records were taken before the layout change
  (tests/golden/golden_trials.json): success, completion, failure, the chosen grasp, the lift
  (floats to six significant digits: CPUs differ in the last bits of the contact solve).
- Visuomotor: trials of the default pair's canonical store (paths.CANONICAL_VISUOMOTOR_STORE),
  compared with the stored record itself: success, failure, held object, iterations, stop, final
  distance within 1e-6.
"""

import json
import sqlite3
from pathlib import Path

import pytest

from drake_grasp.core.paths import CANONICAL_VISUOMOTOR_STORE

GOLDEN = json.loads((Path(__file__).parent / "golden" / "golden_trials.json").read_text())
STORE = CANONICAL_VISUOMOTOR_STORE / "results.sqlite"


@pytest.mark.parametrize("case", GOLDEN["niryo"], ids=lambda c: "{object}/{pose}/{gdp}/{trial}".format(**c["spec"]))
def test_niryo_golden(case):
    from drake_grasp.niryo.trial import TrialSpec, run_niryo_trial

    rec = run_niryo_trial(TrialSpec(**case["spec"])).to_dict()
    want = case["record"]
    for k, v in want.items():
        if isinstance(v, float):
            # six significant digits (and 1e-6 near zero): the same trial's contact solve differs in
            # the last bits between CPUs (drill/0/right/1's slip_mm by 1.5e-6 of 22.3 mm on an AMD EPYC)
            assert rec[k] == pytest.approx(v, rel=1e-6, abs=1e-6), k
        else:
            assert rec[k] == v, k
    # the executed grasp is recorded whole: its closing axis (a unit vector) and its jaw width
    if rec["grasp_xyz"]:
        assert abs(sum(c * c for c in rec["grasp_axis"]) - 1.0) < 1e-3
        assert 0.0 < rec["grasp_width_m"] < 0.1


@pytest.mark.parametrize("case", GOLDEN["visuomotor"], ids=lambda c: c["key"])
def test_visuomotor_golden(case):
    from drake_grasp.visuomotor.trial import VisuomotorSpec, run_trial_record

    db = sqlite3.connect(STORE)
    spec, stored = db.execute("SELECT spec, record FROM trials WHERE campaign = ? AND key = ?",
                              (case["campaign"], case["key"])).fetchone()
    db.close()
    spec, stored = json.loads(spec), json.loads(stored)
    # the store's network campaigns name the default pair by the paths it was run from (its
    # config records their SHA-256s): run them with the default pair
    spec["weights"] = None
    rec = run_trial_record(VisuomotorSpec(**spec))
    for k in ("success", "failure", "held", "iterations_run", "stop"):
        assert rec[k] == stored[k], k
    assert rec["final_distance_m"] == pytest.approx(stored["final_distance_m"], abs=1e-6)
