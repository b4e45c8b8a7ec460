"""Re-records the Niryo golden trials (tests/golden/golden_trials.json "niryo") for a deliberate
change of behaviour: the same four trial specs (keys and seeds) run again and their records
replace the stored ones. Visuomotor entries are left as they are.

    PYTHONPATH=. .venv/bin/python tests/golden/record_niryo_golden.py
"""

import json
from pathlib import Path

from drake_grasp.niryo.trial import run_niryo_trial, TrialSpec

PATH = Path(__file__).parent / "golden_trials.json"
FIELDS = ("success", "completed", "failure", "phase_reached", "grasp_rank", "grasps_detected", "calibration_method",
          "lift_height_m", "slip_mm", "grasp_xyz", "sim_time_s", "pose", "pose_index")


def main():
    golden = json.loads(PATH.read_text())
    for case in golden["niryo"]:
        rec = run_niryo_trial(TrialSpec(**case["spec"])).to_dict()
        old = case["record"]
        case["record"] = {k: rec[k] for k in FIELDS}
        print(f"{TrialSpec(**case['spec']).key}: {old['failure'] or 'ok'} -> {rec['failure'] or 'ok'} "
              f"({rec['calibration_method']})", flush=True)
    PATH.write_text(json.dumps(golden, indent=1))


if __name__ == "__main__":
    main()
