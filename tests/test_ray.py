"""RayExecutor: the local pool's semantics on Ray (results, a dead worker's retry and error record,
an item's own error, the weights check naming the node) and the same trial records as the local
pool for a small campaign of each system. One local Ray instance (2 CPUs) for the whole session."""

from __future__ import annotations

import os
import signal
import sys

import pytest

ray = pytest.importorskip("ray")

from drake_grasp.core import executor_ray  # noqa: E402
from drake_grasp.core.errors import DrakeGraspError  # noqa: E402
from drake_grasp.core.executor_ray import NodeWeightsError, RayExecutor  # noqa: E402

# this module's functions travel to the workers by value (the workers cannot import tests/)
ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])


@pytest.fixture(scope="session")
def local_ray():
    executor_ray.connect(workers=2)  # one instance for the session; stopped at exit
    yield
    ray.shutdown()


def _square(x):
    return x * x


def _raise(x):
    raise ValueError(f"bad item {x}")


def _die_once(args):
    x, marker = args
    if not os.path.exists(marker):
        open(marker, "w").close()
        os.kill(os.getpid(), signal.SIGKILL)
    return x


def _die(x):
    os.kill(os.getpid(), signal.SIGKILL)


def test_without_ray_a_one_line_install_hint(monkeypatch):
    monkeypatch.setattr(executor_ray, "ray", None)
    with pytest.raises(DrakeGraspError, match=r"Ray is not installed: pip install -e '\.\[ray\]'"):
        RayExecutor(2)


def test_results_and_an_items_own_error(local_ray):
    ex = RayExecutor(2, on_lost=lambda item, reason: ("lost", item, reason))
    assert sorted(ex.map_unordered(_square, range(6))) == [0, 1, 4, 9, 16, 25]
    (lost,) = list(ex.map_unordered(_raise, [7]))
    assert lost[:2] == ("lost", 7) and "ValueError: bad item 7" in lost[2]
    ex.close()


def test_a_dead_worker_is_retried_once_then_given_up(local_ray, tmp_path):
    ex = RayExecutor(2, on_lost=lambda item, reason: ("lost", item, reason))
    assert list(ex.map_unordered(_die_once, [(5, str(tmp_path / "m"))])) == [5]  # the retry ran it
    (lost,) = list(ex.map_unordered(_die, [3]))
    assert lost[:2] == ("lost", 3) and "tried 2 times" in lost[2] and "Worker" in lost[2]
    ex.close()


def test_a_node_with_other_weights_is_an_error_naming_it(local_ray, tmp_path):
    w = tmp_path / "w.pt"
    w.write_bytes(b"other weights")
    ex = RayExecutor(2, expected_weights=[(str(w), "0" * 64)], on_lost=lambda item, reason: reason)
    with pytest.raises(NodeWeightsError, match=r"node .*\(.*\): .*w\.pt has SHA-256 .* the campaign config records 0000"):
        list(ex.map_unordered(_square, [1, 2]))
    ex.close()


_TIMING = ("wall_s", "sim_wall_s", "wall_time_s")


def _comparable(records):
    """The records without their wall times (the only fields that may differ between runs)."""
    return sorted(({k: v for k, v in r.items() if k not in _TIMING and not k.endswith("_ms")} for r in records),
                  key=lambda r: r["key"])


@pytest.mark.slow
def test_visuomotor_records_identical_on_ray_and_local_pool(local_ray, tmp_path):
    from drake_grasp.visuomotor.trial import run_campaign, visuomotor_specs

    specs = visuomotor_specs("single", "gpd", 3, seed=0)
    local = run_campaign(specs, tmp_path / "local", workers=2, progress=False)
    on_ray = run_campaign(specs, tmp_path / "ray", workers=2, progress=False, executor="ray")
    assert len(on_ray) == 3 and _comparable(on_ray) == _comparable(local)


@pytest.mark.slow
def test_niryo_records_identical_on_ray_and_local_pool(local_ray, tmp_path):
    from drake_grasp.core.paths import DEFAULT_GRCONVNET
    from drake_grasp.core.weights import weights_sha256
    from drake_grasp.niryo.protocol import niryo_specs, run_campaign

    specs = niryo_specs(["cube"], 1, ["perpendicular"], 2, seed=0)
    config = {"grconvnet_sha256": weights_sha256(DEFAULT_GRCONVNET)}
    local = run_campaign(specs, tmp_path / "local", workers=2, config=config, progress=False)
    on_ray = run_campaign(specs, tmp_path / "ray", workers=2, config=config, progress=False, executor="ray")
    assert len(on_ray) == 2 and _comparable(on_ray) == _comparable(local)
