"""RayExecutor: the local pool's semantics on Ray (results, a dead worker's retry and error record,
an item's own error, the weights check naming the node) and the same trial records as the local
pool for a small campaign of each system. One local Ray instance (2 CPUs) for the whole session."""

from __future__ import annotations

import json
import os
import signal
import sys

import pytest

from drake_grasp.core import executor_ray
from drake_grasp.core.errors import DrakeGraspError
from drake_grasp.core.executor_ray import NodeWeightsError, RayExecutor

ray = executor_ray.ray  # None without the ray extra: only the install-hint tests run then
if ray is not None:
    # this module's functions travel to the workers by value (the workers cannot import tests/)
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])


@pytest.fixture(scope="session")
def local_ray():
    if ray is None:
        pytest.skip("ray is not installed (pip install -e '.[ray]')")
    executor_ray.connect(workers=2)  # one instance for the session (~10 s to start here)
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


def test_cli_executor_ray_without_ray_is_the_install_hint(monkeypatch, tmp_path, capsys):
    from drake_grasp.cli.app import main

    monkeypatch.setattr(executor_ray, "ray", None)
    rc = main(["experiment", "visuomotor", "--scenario", "single", "--method", "gpd", "--trials", "1",
               "--out", str(tmp_path / "o"), "--executor", "ray"])
    assert rc != 0 and "Ray is not installed: pip install -e '.[ray]'" in capsys.readouterr().err
    assert not (tmp_path / "o" / "results.sqlite").exists()  # refused before any trial


def test_address_needs_executor_ray(tmp_path, capsys):
    from drake_grasp.cli.app import main

    rc = main(["experiment", "niryo", "--objects", "cube", "--trials", "1", "--out", str(tmp_path / "o"),
               "--address", "127.0.0.1:6390"])
    assert rc != 0 and "--address 127.0.0.1:6390: needs --executor ray" in capsys.readouterr().err


def test_results_and_an_items_own_error(local_ray):
    ex = RayExecutor(2, on_lost=lambda item, reason: ("lost", item, reason))
    assert sorted(ex.map_unordered(_square, range(6))) == [0, 1, 4, 9, 16, 25]
    (lost,) = list(ex.map_unordered(_raise, [7]))
    assert lost[:2] == ("lost", 7) and "ValueError: bad item 7" in lost[2]
    ex.close()


def _niceness(_):
    return os.nice(0)


def test_the_local_instance_runs_its_workers_at_normal_priority(local_ray):
    # Ray's default niceness 15 put every trial below the driver and the daemons (0.97x the local
    # pool's throughput on 2 cores, benchmarks/ray_results.json); executor_ray starts it at 0
    assert list(RayExecutor(2).map_unordered(_niceness, [0])) == [executor_ray.WORKER_NICENESS]


def test_a_dead_worker_is_retried_once_then_given_up(local_ray, tmp_path):
    ex = RayExecutor(2, on_lost=lambda item, reason: ("lost", item, reason))
    assert list(ex.map_unordered(_die_once, [(5, str(tmp_path / "m"))])) == [5]  # the retry ran it
    (lost,) = list(ex.map_unordered(_die, [3]))
    assert lost[:2] == ("lost", 3) and "tried 2 times" in lost[2] and "Worker" in lost[2]
    ex.close()


def test_a_node_with_other_weights_is_an_error_naming_it(local_ray, tmp_path):
    w = tmp_path / "w.pt"
    w.write_bytes(b"other weights")
    assert sorted(RayExecutor(2).map_unordered(_square, [1, 2])) == [1, 4]  # the workers are warm now:
    ex = RayExecutor(2, expected_weights=[(str(w), "0" * 64)], on_lost=lambda item, reason: reason)
    with pytest.raises(NodeWeightsError, match=r"node .*\(.*\): .*w\.pt has SHA-256 .* the campaign config records 0000"):
        list(ex.map_unordered(_square, [1, 2]))  # a warm worker checks again for another campaign
    ex.close()


# each ~12 s on an idle 2-core machine, ~45 s on a loaded one: not slow-marked, so the
# determinism across executors is checked on every run
_TIMING = ("wall_s", "sim_wall_s", "wall_time_s")


def _comparable(records):
    """The records without their wall times (the only fields that may differ between runs)."""
    return sorted(({k: v for k, v in r.items() if k not in _TIMING and not k.endswith("_ms")} for r in records),
                  key=lambda r: r["key"])


def test_visuomotor_records_identical_on_ray_and_local_pool(local_ray, tmp_path):
    from drake_grasp.visuomotor.trial import run_campaign, visuomotor_specs

    specs = visuomotor_specs("single", "gpd", 3, seed=0)
    local = run_campaign(specs, tmp_path / "local", workers=2, progress=False)
    on_ray = run_campaign(specs, tmp_path / "ray", workers=2, progress=False, executor="ray")
    assert len(on_ray) == 3 and _comparable(on_ray) == _comparable(local)


def test_niryo_records_identical_on_ray_and_local_pool(local_ray, tmp_path):
    from drake_grasp.core.paths import DEFAULT_GRCONVNET
    from drake_grasp.core.weights import weights_sha256
    from drake_grasp.niryo.protocol import niryo_specs, run_campaign

    specs = niryo_specs(["cube"], 1, ["perpendicular"], 2, seed=0)
    config = {"grconvnet_sha256": weights_sha256(DEFAULT_GRCONVNET)}
    local = run_campaign(specs, tmp_path / "local", workers=2, config=config, progress=False)
    on_ray = run_campaign(specs, tmp_path / "ray", workers=2, config=config, progress=False, executor="ray")
    assert len(on_ray) == 2 and _comparable(on_ray) == _comparable(local)


def _tree(folder):
    """{relative path: bytes} of every file under folder."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_grconvnet_dataset_on_ray_is_the_local_folder_byte_for_byte(local_ray, tmp_path):
    from drake_grasp.niryo.dataset import generate

    local, on_ray = tmp_path / "local", tmp_path / "ray"
    generate(local, 4, seed=6, workers=2, progress=False)
    s = generate(on_ray, 4, seed=6, workers=2, progress=False, executor="ray")
    assert s["written"] == 4 and s["executor"] == "ray"
    a, b = _tree(local), _tree(on_ray)
    assert len(a) == 4 * 5 + 1 and a == b  # 5 files a scene (images, labels, camera) and dataset.json


def test_visuomotor_dataset_on_ray_is_the_local_folder_byte_for_byte(local_ray, tmp_path):
    from drake_grasp.visuomotor.dataset import generate

    local, on_ray = tmp_path / "local", tmp_path / "ray"
    generate(local, 256, seed=4, workers=2, progress=False)  # two chunks, one per worker
    generate(on_ray, 256, seed=4, workers=2, progress=False, executor="ray")
    a, b = _tree(local), _tree(on_ray)
    assert sorted(a) == ["chunk_00000.npz", "chunk_00001.npz", "collection.json"] == sorted(b)
    assert a["chunk_00000.npz"] == b["chunk_00000.npz"] and a["chunk_00001.npz"] == b["chunk_00001.npz"]
    # collection.json differs only in the command's --out
    strip = lambda d: {k: v for k, v in json.loads(d["collection.json"]).items() if k != "command"}  # noqa: E731
    assert strip(a) == strip(b)


@pytest.mark.slow
def test_on_policy_collection_on_ray_is_the_local_chunk(local_ray, tmp_path):
    from drake_grasp.visuomotor.onpolicy import collect

    local, on_ray = tmp_path / "local", tmp_path / "ray"
    collect(local, 4, None, seed=1, workers=1, progress=False)  # one chunk of 4 approaches
    s = collect(on_ray, 4, None, seed=1, workers=2, progress=False, executor="ray")
    assert s["written"] > 0
    a, b = _tree(local), _tree(on_ray)
    assert sorted(a) == ["chunk_00000.npz", "collection.json"] and a == b


def test_hold_tables_built_on_ray_are_the_local_files_byte_for_byte(local_ray, tmp_path):
    import numpy as np

    from drake_grasp.core.antipodal import AntipodalGrasps
    from drake_grasp.core.holds import HoldTest, build_tables
    from drake_grasp.core.objects import get_object

    model = get_object("sphere")
    g = AntipodalGrasps(np.array([[0, 0, 0], [0, 0.02, 0]], float), np.array([[1, 0, 0], [1, 0, 0]], float),
                        np.full(2, 0.06))
    items, test = [(model, g, np.array([0.0, 0.0, -1.0]))], HoldTest(sweep_s=1.2)
    a = build_tables(items, tmp_path / "ray", test, workers=2, executor="ray")
    b = build_tables(items, tmp_path / "local", test, workers=1)
    assert a[0]["held"] == b[0]["held"] == 1 and a[0]["file"] == b[0]["file"]
    assert (tmp_path / "ray" / a[0]["file"]).read_bytes() == (tmp_path / "local" / b[0]["file"]).read_bytes()
