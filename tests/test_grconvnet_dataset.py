"""The GR-ConvNet dataset generator: its labels can be rebuilt from the saved images (relabel)."""

import pytest

from drake_grasp.niryo.dataset import (DatasetError, RelabelError, data_command, find_samples, generate, relabel,
                                             sample_path)
from drake_grasp.niryo.rectangles import read_cornell


def test_relabel_reproduces_the_generators_labels_and_refuses_a_wrong_seed(tmp_path):
    out = tmp_path / "ds"
    summary = generate(out, 2, seed=3, workers=1, progress=False)
    assert summary["written"] == 2
    written = [read_cornell(sample_path(out, i, "cpos.txt")) for i in range(2)]
    assert sum(len(r) for r in written) > 0  # at least one scene has a graspable object in view
    for i in range(2):
        sample_path(out, i, "cpos.txt").write_text("")  # labels lost
    res = relabel(out, seed=3, workers=1, progress=False)
    assert res["relabelled"] == 2
    again = [read_cornell(sample_path(out, i, "cpos.txt")) for i in range(2)]
    assert [[(r.x, r.y, r.angle) for r in rs] for rs in again] == [[(r.x, r.y, r.angle) for r in rs] for rs in written]
    assert len(find_samples(out)) == 2
    with pytest.raises(RelabelError, match="pcd0000camera.json.*seed 4"):
        relabel(out, seed=4, workers=1, progress=False)
    with pytest.raises(RelabelError, match="no pcdNNNNcamera.json"):
        (tmp_path / "empty").mkdir()
        relabel(tmp_path / "empty", seed=3, workers=1, progress=False)
    # the folder remembers its seed: resuming it with another one is refused, nothing is written
    assert data_command(out) == f"drake-grasp dataset grconvnet --out {out} --scenes 2 --seed 3"
    with pytest.raises(DatasetError, match="dataset.json.*seed = 3, not 5"):
        generate(out, 4, seed=5, workers=1, progress=False)
    assert len(find_samples(out)) == 2


def test_unknown_approach_is_refused():
    import numpy as np
    from pydrake.math import RigidTransform

    from drake_grasp.niryo.dataset import rectangles_for_scene

    with pytest.raises(ValueError, match="approaches.*sideways"):
        rectangles_for_scene([], None, RigidTransform(), None, np.zeros((4, 4)), np.random.default_rng(0),
                             approaches=("ray", "sideways"))
