"""Speed-ups keep results to the bit (issue 32): whole trial records and dataset chunks compared
exactly with what the code before them produced (the records' floats to 1e-9 relative, since
CPUs differ in the contact solve's last bits; the chunks' arrays by their SHA-256).

- tests/golden/visuomotor_exact_records.json: the records (every field but the wall times) of nine
  trials run by commit 047eb5f (before the issue 32 changes): the six golden trials of
  results/visuomotor_m2h2 and three more (clutter-moving ctr, clutter oracle). Four run by default
  (~40 s), all nine with DRAKE_GRASP_EXACT_ALL=1. Their specs name no weights (the default pair
  then): they run with the pair that recorded them (RECORDED_WITH), whatever the default is now.
- tests/golden/visuomotor_dataset_digests.json: SHA-256 of every array of dataset chunks 0 and 3 of
  seed 7 written by that commit's `dataset._chunk` (depth images, offsets, cost labels, hands, ...).
"""

import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest

GOLDEN = Path(__file__).parent / "golden"
RECORDS = json.loads((GOLDEN / "visuomotor_exact_records.json").read_text())
DEFAULT_KEYS = {"clutter/ctr/noise/0000", "clutter-moving/ctr/clean/0000", "clutter-moving/ctr/clean/0001",
                "clutter/oracle/clean/0000"}
CASES = [c for c in RECORDS if os.environ.get("DRAKE_GRASP_EXACT_ALL") or c["record"]["key"] in DEFAULT_KEYS]
RECORDED_WITH = ("models/costtogo.pt", "models/costtogo_m2h2.pt")  # the default pair at commit 047eb5f


@pytest.mark.parametrize("case", CASES, ids=lambda c: c["record"]["key"])
def test_trial_record_is_bit_identical(case):
    import torch

    from drake_grasp.visuomotor.trial import VisuomotorSpec, run_trial_record

    from drake_grasp.core.paths import ROOT

    torch.set_num_threads(1)  # as the campaign workers (and the reference run)
    spec = dict(case["spec"])
    if spec["weights"] is None and spec["method"] in ("ctr", "reg", "reg+ctr"):
        spec["weights"] = [str(ROOT / w) for w in RECORDED_WITH]
    rec = run_trial_record(VisuomotorSpec(**spec))
    got = {k: v for k, v in rec.items() if k not in ("wall_s", "sim_wall_s")}
    got["weights"] = case["spec"]["weights"]  # the record names the spec's weights: as recorded
    # through JSON as the reference went (floats round-trip exactly)
    _same(json.loads(json.dumps(got, sort_keys=True)), case["record"], case["record"]["key"])


def _same(got, want, where: str) -> None:
    """Equal, every field; floats to 1e-9 relative (1e-12 near zero). On the reference machine the
    records are equal to the bit. Another CPU's contact solve differs in the last bits: on an AMD
    EPYC, clutter/ctr/noise/0000's gripper_q was off by 1.2e-15 relative and a resting object's rise
    by 7e-18 m, at commit 66ccb74 as well. Any change of the code's path moves them far more."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and set(got) == set(want), f"{where}: fields differ"
        for k in want:
            _same(got[k], want[k], f"{where}/{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want)):
            _same(g, w, f"{where}[{i}]")
    elif isinstance(want, float) and isinstance(got, float):
        assert got == pytest.approx(want, rel=1e-9, abs=1e-12), where
    else:
        assert got == want, where


def test_dataset_chunks_are_bit_identical():
    from drake_grasp.visuomotor import dataset as D

    want = json.loads((GOLDEN / "visuomotor_dataset_digests.json").read_text())
    D._init()
    with tempfile.TemporaryDirectory() as out:
        for c, digests in want.items():
            D._chunk((out, int(c), 7))
            z = np.load(Path(out) / f"chunk_{int(c):05d}.npz")
            got = {k: hashlib.sha256(np.ascontiguousarray(z[k]).tobytes()).hexdigest() for k in sorted(z.files)}
            assert got == digests, f"chunk {c}: arrays differ: {sorted(k for k in got if got[k] != digests.get(k))}"
