"""Reliability: nothing lost or hung when a worker dies, a bad results folder or database is found
before any trial runs, a second process on the same folder is refused, an interrupted campaign
says how many trials it stored."""

import contextlib
import dataclasses
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from drake_grasp.core.executor import LocalPoolExecutor, WorkerLost, check_workers, exit_reason
from drake_grasp.core.store import FolderLock, Interrupted, ResultsStore, StoreError, run_stored_campaign


@dataclasses.dataclass(frozen=True)
class Spec:
    trial: int
    seed: int = 0

    @property
    def key(self) -> str:
        return f"t/{self.trial:03d}"


def square(x):
    return x * x


def pid_of(_):
    return os.getpid()


def die_on(item):
    """Item 3 kills its own worker every time; item 5 only on its first try (a marker file says)."""
    x, folder = item
    marker = Path(folder) / f"tried_{x}"
    if x == 3 or (x == 5 and not marker.exists()):
        marker.touch()
        os.kill(os.getpid(), signal.SIGKILL)
    return x


def raises(x):
    if x == 2:
        raise ValueError("a bad item")
    return x


def trial_dying_on_2(spec):
    if spec.trial == 2:
        os.kill(os.getpid(), signal.SIGKILL)
    return dataclasses.asdict(spec), {"key": spec.key, "trial": spec.trial, "success": True}


def test_the_pool_maps_every_item():
    ex = LocalPoolExecutor(2)
    assert sorted(ex.map_unordered(square, range(7))) == [x * x for x in range(7)]


def test_workers_are_replaced_after_their_tasks_against_the_pydrake_leak():
    ex = LocalPoolExecutor(1, tasks_per_worker=2)
    pids = list(ex.map_unordered(pid_of, range(5)))
    assert len(set(pids)) == 3 and os.getpid() not in pids


def test_a_dead_worker_s_item_is_retried_once_then_given_up_with_the_signal(tmp_path):
    ex = LocalPoolExecutor(2, on_lost=lambda item, reason: ("lost", item[0], reason))
    out = list(ex.map_unordered(die_on, [(x, str(tmp_path)) for x in range(8)]))
    lost = [o for o in out if isinstance(o, tuple)]
    assert sorted(o for o in out if not isinstance(o, tuple)) == [0, 1, 2, 4, 5, 6, 7]  # 5 held on its retry
    assert lost == [("lost", 3, "worker killed by signal 9 (SIGKILL) (tried 2 times)")]


def test_an_item_that_raises_is_reported_not_retried():
    with pytest.raises(WorkerLost, match="raised ValueError: a bad item"):
        list(LocalPoolExecutor(1).map_unordered(raises, range(4)))


def test_exit_reasons_and_worker_checks():
    assert exit_reason(-9) == "killed by signal 9 (SIGKILL)" and exit_reason(3) == "exit code 3"
    with pytest.raises(ValueError, match="--workers must be >= 1, not 0"):
        check_workers(0)
    with pytest.raises(ValueError, match="each worker holds about 800 MB"):
        check_workers(100000)
    n, warning = check_workers((os.cpu_count() or 1) + 1)
    assert "cores" in warning
    assert check_workers(2, trials=1) == (1, None)


def test_a_campaign_whose_worker_dies_ends_with_every_other_trial_stored(tmp_path):
    specs = [Spec(t) for t in range(6)]
    recs = run_stored_campaign(tmp_path, "c", {}, specs, trial_dying_on_2, workers=2, progress=False)
    assert len(recs) == 6
    by = {r["trial"]: r for r in recs}
    assert all(by[t]["success"] for t in (0, 1, 3, 4, 5))
    assert by[2]["failure"] == "error: worker killed by signal 9 (SIGKILL) (tried 2 times)"


@pytest.mark.parametrize("content, why", [(b"", "is empty"), (b"garbage" * 100, "not a usable"),
                                          (None, "not a usable")])
def test_a_bad_database_is_refused_before_any_trial(tmp_path, content, why):
    db = tmp_path / "results.sqlite"
    if content is None:  # a real store, truncated
        st = ResultsStore(db)
        st.register("c", {})
        for t in range(200):
            st.add("c", f"k{t}", {}, {"key": f"k{t}", "pad": "x" * 500})
        st.close()
        db.write_bytes(db.read_bytes()[: db.stat().st_size // 2])
    else:
        db.write_bytes(content)
    ran = []
    with pytest.raises(StoreError, match=why):
        run_stored_campaign(tmp_path, "c", {}, [Spec(0)], lambda s: ran.append(s), workers=0, progress=False)
    assert ran == [] and db.exists()  # nothing run, nothing deleted


def test_an_out_that_is_a_file_or_read_only_is_refused(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(StoreError, match="is a file, not a folder"):
        run_stored_campaign(f, "c", {}, [Spec(0)], lambda s: None, workers=0, progress=False)
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("running as a user who can write anywhere (root)")
        with pytest.raises(StoreError, match="not writable"):
            run_stored_campaign(ro, "c", {}, [Spec(0)], lambda s: None, workers=0, progress=False)
    finally:
        ro.chmod(0o755)


def test_a_read_only_database_is_found_before_a_trial_runs(tmp_path):
    st = ResultsStore(tmp_path / "results.sqlite")
    st.close()
    ran = []
    import drake_grasp.core.store as store_module

    real = store_module.ResultsStore.check_writable

    def read_only(self):  # as sqlite answers for a file it may not write (root may write any file)
        self._db.close()
        self._db = sqlite3.connect(f"file:{self.path}?mode=ro", uri=True)
        real(self)

    store_module.ResultsStore.check_writable = read_only
    try:
        with pytest.raises(StoreError, match="cannot be written"):
            run_stored_campaign(tmp_path, "c", {}, [Spec(0)], lambda s: ran.append(s), workers=0, progress=False)
    finally:
        store_module.ResultsStore.check_writable = real
    assert ran == []


def test_a_second_process_on_the_same_folder_is_refused(tmp_path):
    with FolderLock(tmp_path):
        with pytest.raises(StoreError, match=f"another process \\(pid {os.getpid()}\\)"):
            run_stored_campaign(tmp_path, "c", {}, [Spec(0)], lambda s: None, workers=0, progress=False)
    assert not (tmp_path / ".lock").exists()


def test_an_interrupted_campaign_keeps_its_trials_and_says_so(tmp_path):
    def fn(spec):
        if spec.trial == 3:
            raise KeyboardInterrupt
        return dataclasses.asdict(spec), {"key": spec.key, "trial": spec.trial}

    specs = [Spec(t) for t in range(6)]
    with pytest.raises(Interrupted, match="interrupted: 3 of 6 trials of c are stored in .*--resume"):
        run_stored_campaign(tmp_path, "c", {}, specs, fn, workers=0, progress=False)
    recs = run_stored_campaign(tmp_path, "c", {}, specs, lambda s: (dataclasses.asdict(s), {"key": s.key}),
                               workers=0, resume=True, progress=False)
    assert len(recs) == 6


LEADER = textwrap.dedent("""
    import dataclasses, sys, time
    sys.path.insert(0, {tests!r})
    from test_reliability import Spec, slow_trial
    from drake_grasp.core.store import Interrupted, run_stored_campaign
    try:
        run_stored_campaign({out!r}, "c", {{}}, [Spec(t) for t in range(40)], slow_trial, workers=2, progress=False)
    except Interrupted as e:
        print(e, flush=True)
        sys.exit(130)
""")


def slow_trial(spec):
    time.sleep(0.3)
    return dataclasses.asdict(spec), {"key": spec.key, "trial": spec.trial}


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_to_the_leader_stops_the_workers_and_keeps_the_finished_trials(tmp_path, sig):
    code = LEADER.format(tests=str(Path(__file__).parent), out=str(tmp_path))
    # SIGINT handled as a terminal's Ctrl-C: a leader started from a background job inherits it ignored
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    db = tmp_path / "results.sqlite"
    deadline = time.time() + 60
    while time.time() < deadline:
        time.sleep(0.2)
        if _stored(db) >= 3:
            break
    children = _children(p.pid)
    p.send_signal(sig)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 130, err
    stored = _stored(db)
    assert 3 <= stored < 40
    assert out.strip() == f"interrupted: {stored} of 40 trials of c are stored in {tmp_path}; rerun the same command with --resume to finish"
    assert "Traceback" not in err
    time.sleep(1.0)
    assert [c for c in children if _alive(c)] == []  # no orphaned worker or forkserver


def test_a_killed_leader_keeps_every_committed_trial_and_a_finished_store_is_one_file(tmp_path):
    """The store runs a campaign in SQLite's write-ahead log (no fsync a record): a leader killed with
    SIGKILL mid-campaign loses no committed trial (the log is replayed at the next open, and --resume
    finishes); a campaign that ends folds the log back, leaving results.sqlite alone."""
    code = LEADER.format(tests=str(Path(__file__).parent), out=str(tmp_path))
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    db = tmp_path / "results.sqlite"
    deadline, seen = time.time() + 60, 0
    while time.time() < deadline and seen < 4:
        time.sleep(0.2)
        seen = _stored(db)
    os.killpg(p.pid, signal.SIGKILL)  # the leader and its workers, no chance to clean up
    p.communicate(timeout=30)
    assert (tmp_path / "results.sqlite-wal").exists()  # killed mid-campaign: the log is still there
    stored = _stored(db)
    assert 4 <= seen <= stored < 40
    recs = run_stored_campaign(tmp_path, "c", {}, [Spec(t) for t in range(40)],
                               lambda s: (dataclasses.asdict(s), {"key": s.key, "trial": s.trial}),
                               workers=0, resume=True, progress=False)
    assert len(recs) == 40
    assert not (tmp_path / "results.sqlite-wal").exists() and not (tmp_path / "results.sqlite-shm").exists()
    with contextlib.closing(sqlite3.connect(f"file:{db}?mode=ro", uri=True)) as con:
        assert con.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
        assert con.execute("SELECT COUNT(*) FROM trials").fetchone()[0] == 40


def _stored(db: Path) -> int:
    """Trials stored so far in a campaign another process writes; 0 before the leader has made the
    file or its tables (the file exists a moment before the schema). Each reader is closed at once:
    the last connection to close folds the write-ahead log back."""
    if not db.exists():
        return 0
    with contextlib.closing(sqlite3.connect(db)) as con:
        if con.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'trials'").fetchone() is None:
            return 0
        return con.execute("SELECT COUNT(*) FROM trials").fetchone()[0]


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    kids = [int(x) for x in out.split()]
    return kids + [g for k in kids for g in _children(k)]


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as f:
            return "State:\tZ" not in f.read()
    except OSError:
        return False


# ---- bad input through the command line: exit 2, one line naming the problem, nothing run -------
SCENARIOS = {
    "empty.yaml": (b"", "field objects: the scenario has no object to pick"),
    "binary.yaml": (b"\xff\xfe\x00bad", "not UTF-8 text"),
    "inf.yaml": (b"objects:\n  - name: cube\n    xy: [.inf, 0]\n", "field objects[0].xy: [inf, 0.0] has a value that is not a finite number"),
    "nan.yaml": (b"objects:\n  - name: cube\nplant:\n  time_step: .nan\n", "field plant.time_step: nan s is outside"),
    "unknown.yaml": (b"objects:\n  - name: cube\nworkspace:\n  centre: [0.2, 0]\n", "field workspace: The fields ['centre'] were unknown"),
    "overlap.yaml": (b"objects:\n  - {name: cube, xy: [0.26, 0.0]}\n  - {name: sphere, xy: [0.265, 0.0]}\n",
                     "field objects[1].xy: sphere at (0.265, 0.000) overlaps objects[0]"),
    "far.yaml": (b"workspace: {center: [5, 5]}\nobjects:\n  - {name: cube, xy: [5, 5]}\n", "field workspace: the 15 cm square at (5.000, 5.000) is not on the table"),
    "crowd.yaml": (b"objects:\n" + b"  - {name: cube}\n" * 50, "no spot in the 15 cm workspace keeps cube clear"),
    "malformed.yaml": (b"objects: [\n", "malformed YAML at line"),
}


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_a_bad_scenario_file_is_one_line(tmp_path, capsys, name):
    from drake_grasp.cli import main

    content, message = SCENARIOS[name]
    (tmp_path / name).write_bytes(content)
    assert main(["pick", "--scenario", str(tmp_path / name)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {tmp_path / name}") and message in err[0], err


def test_the_same_object_twice_gets_two_instances():
    from drake_grasp.core.scenario import load_scenario
    from drake_grasp.core.station import make_station

    s = load_scenario(data="objects:\n  - {name: cube}\n  - {name: cube}\n")
    st = make_station(s)
    assert list(st.objects) == ["cube", "cube_1"]
    a, b = (st.plant.GetDefaultFloatingBaseBodyPose(st.object_body(k)).translation() for k in st.objects)
    assert abs(a[0] - b[0]) > 0.04 or abs(a[1] - b[1]) > 0.04  # apart: 5 cm cubes side by side at least


FLAGS = [
    (["experiment", "niryo", "--trials", "0"], "argument --trials: must be >= 1, not 0"),
    (["experiment", "niryo", "--trials", "-3"], "argument --trials: must be >= 1, not -3"),
    (["experiment", "niryo", "--poses", "0"], "argument --poses: must be >= 1, not 0"),
    (["experiment", "visuomotor", "--trials", "0"], "argument --trials: must be >= 1, not 0"),
    (["dataset", "grconvnet", "--out", "x", "--scenes", "-1"], "argument --scenes: must be >= 1, not -1"),
    (["pick", "--object", "cube", "--seed", "-1"], "argument --seed: must be >= 0, not -1"),
    (["pick", "--object", "cube", "--time-step", "0"], "argument --time-step: must be > 0.0 s, not 0"),
    (["pick", "--object", "cube", "--time-step", "nan"], "argument --time-step: 'nan' is not a finite number"),
    (["pick", "--object", "cube", "--time-step", "1"], "argument --time-step: must be <= 0.05 s, not 1"),
    (["detect", "--bundle", "b", "--n", "-1"], "argument --n: must be >= 1, not -1"),
    (["experiment", "niryo", "--workers", "100000"], "--workers 100000: each worker holds about 800 MB"),
    (["dataset", "grconvnet", "--out", "x", "--relabel", "--objects", "cube"], "--relabel: runs on the local pool"),
    (["dataset", "visuomotor", "--out", "x", "--on-policy", "--objects", "cube"], "--objects: for offline data only"),
    (["dataset", "visuomotor", "--out", "x", "--address", "127.0.0.1:6390"], "--address 127.0.0.1:6390: needs --executor ray"),
    (["dataset", "grconvnet", "--out", "x", "--objects", "no_such_thing"], "--objects no_such_thing: unknown object"),
]


@pytest.mark.parametrize("argv, message", FLAGS, ids=lambda v: " ".join(v) if isinstance(v, list) else "")
def test_a_bad_flag_is_one_line(capsys, argv, message, tmp_path, monkeypatch):
    from drake_grasp.cli import main

    monkeypatch.chdir(tmp_path)  # a relative --out lands here, and must not be created

    if argv[:2] == ["experiment", "niryo"]:
        argv = argv + ["--out", str(tmp_path / "out")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], err
    assert not (tmp_path / "out" / "results.sqlite").exists()  # nothing registered
    assert not (tmp_path / "x").exists()  # a refused dataset command creates no folder


def test_demo_refuses_a_folder_that_is_not_a_demo_s(tmp_path, capsys):
    from drake_grasp.cli import main

    st = ResultsStore(tmp_path / "results.sqlite")
    st.register("niryo", {"trials": 7})
    st.add("niryo", "k", {}, {"key": "k"})
    st.close()
    before = (tmp_path / "results.sqlite").read_bytes()
    assert main(["demo", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "holds campaign niryo, not a previous demo's outputs" in err and "--force" in err
    assert (tmp_path / "results.sqlite").read_bytes() == before  # nothing deleted


def test_bad_weights_are_found_before_any_trial(tmp_path, capsys):
    from drake_grasp.cli import main

    for name, content in (("empty.pt", b""), ("random.pt", os.urandom(2000))):
        (tmp_path / name).write_bytes(content)
        out = tmp_path / f"out_{name}"
        assert main(["experiment", "visuomotor", "--trials", "2", "--weights", str(tmp_path / name), "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: --weights:"), err
        assert not out.exists()
    assert main(["experiment", "visuomotor", "--method", "gpd", "--weights", "models/costtogo.pt", "--out", str(tmp_path / "g")]) == 2
    assert "weights are for the network methods" in capsys.readouterr().err


def test_detect_into_a_missing_folder_is_refused_before_the_network(tmp_path, capsys):
    from drake_grasp.cli import main

    assert main(["detect", "--bundle", str(tmp_path / "nothing")]) == 2
    assert "not a bundle folder" in capsys.readouterr().err


def test_training_never_replaces_weights_or_a_bundle_silently(tmp_path, capsys):
    from drake_grasp.cli import main

    w = tmp_path / "w.pt"
    w.write_bytes(b"weights")
    for system in ("grconvnet", "visuomotor"):
        assert main(["train", system, "--data", str(tmp_path), "--out", str(w)]) == 2
        assert f"--out {w}: exists; pass --force" in capsys.readouterr().err
    assert w.read_bytes() == b"weights"
    (tmp_path / "rgb.png").write_bytes(b"x")
    assert main(["capture", "--gdp", "left", "--out", str(tmp_path)]) == 2
    assert "holds a bundle already (rgb.png); pass --force" in capsys.readouterr().err


def test_a_cost_network_s_json_is_tied_to_its_weights(tmp_path):
    import json
    import shutil

    from drake_grasp.core.errors import WeightsError
    from drake_grasp.visuomotor.costtogo import load_model

    for f in ("costtogo.pt", "costtogo.json", "costtogo_m2h2.pt"):
        shutil.copy(Path("models") / f, tmp_path / f)
    load_model(tmp_path / "costtogo.pt")
    meta = json.loads((tmp_path / "costtogo.json").read_text())
    (tmp_path / "costtogo.json").write_text(json.dumps({**meta, "config": {**meta["config"], "hidden": 128}}))
    with pytest.raises(WeightsError, match="its config was edited after training"):
        load_model(tmp_path / "costtogo.pt")
    (tmp_path / "costtogo.json").write_text(json.dumps(meta))
    shutil.copy(tmp_path / "costtogo_m2h2.pt", tmp_path / "costtogo.pt")  # the other network's file
    with pytest.raises(WeightsError, match="is not the weights file its costtogo.json was written for"):
        load_model(tmp_path / "costtogo.pt")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_a_dataset_at_once_and_keeps_its_finished_scenes(tmp_path, sig):
    """The generators' pool is terminated (not drained: the queued scenes do not run on), no worker
    is left behind, the command says what is kept, and every kept scene is whole."""
    out = tmp_path / "ds"
    p = subprocess.Popen([str(Path(sys.executable).parent / "drake-grasp"), "dataset", "grconvnet", "--out", str(out),
                          "--scenes", "400", "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    while time.time() < deadline and len(list(out.rglob("pcd*camera.json"))) < 3:
        time.sleep(0.2)
    children = _children(p.pid)
    t = time.time()
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert time.time() - t < 20  # stopped, not drained through 400 scenes
    assert p.returncode == 130, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("interrupted: ") and "of 400 scenes are in" in last and "Traceback" not in err
    kept = sorted(out.rglob("pcd*camera.json"))
    assert 3 <= len(kept) < 400
    for cam in kept:  # whole: its images and labels are there
        stem = cam.name[: -len("camera.json")]
        for suffix in ("r.png", "d.tiff", "cpos.txt", "cneg.txt"):
            assert (cam.parent / f"{stem}{suffix}").is_file()
    time.sleep(1.0)
    assert [c for c in children if _alive(c)] == []
