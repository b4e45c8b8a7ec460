"""A worker of benchmarks/niryo_pose_path.py: runs Niryo protocol trials in the drake_grasp its
PYTHONPATH names (a baseline tree or this one), one JSON spec per stdin line, and answers each with
the trial's record as one JSON line. One torch thread, the default (torch) runtime, as the campaign
workers."""

import json
import os
import sys

OUT = os.fdopen(os.dup(sys.stdout.fileno()), "w")
sys.stdout = sys.stderr  # anything the library prints stays off the answers


def main():
    import torch

    torch.set_num_threads(1)
    from drake_grasp.niryo import trial as T

    T.default_model()
    for line in sys.stdin:
        spec = T.TrialSpec(**json.loads(line)["spec"])
        OUT.write(json.dumps(T.run_niryo_trial(spec).to_dict()) + "\n")
        OUT.flush()


if __name__ == "__main__":
    main()
