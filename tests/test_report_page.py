"""`drake-grasp report`: the page of a small store this test makes (fake records through
ResultsStore), opened in headless Chromium (it renders its tables and images without console
errors, and its trials filter works when driven through the browser); the errors; and one real
visuomotor trial replayed from its stored seed with the outcome it was stored with."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from drake_grasp.cli import main
from drake_grasp.core.store import ResultsStore

OBJECTS, POSES, GDPS, TRIALS = ("cube", "sphere"), (0, 1), ("perpendicular", "left"), (0, 1)


def _niryo_store(run: Path) -> list[dict]:
    """16 trials, 5 of them with a failure (one marker_not_found: no image), and their images."""
    import cv2

    store = ResultsStore(run / "results.sqlite")
    store.register("niryo", {"objects": list(OBJECTS), "poses": 2, "gdps": list(GDPS), "trials": 2, "seed": 0,
                             "approach": "vertical", "grconvnet_sha256": "0123456789abcdef"})
    records, n = [], 0
    (run / "images").mkdir()
    for obj in OBJECTS:
        for pose in POSES:
            for gdp in GDPS:
                for t in TRIALS:
                    key = f"{obj}/{pose}/{gdp}/{t}"
                    failure = [None, "slipped_on_lift", None, "missed", "marker_not_found", "dropped_in_stability"][n % 6]
                    success = failure in (None, "dropped_in_stability")
                    rec = {"key": key, "object": obj, "pose": ["flat", "rotated"][pose], "pose_index": pose, "gdp": gdp,
                           "trial": t, "seed": 1000 + n, "approach": "vertical", "success": success,
                           "completed": failure is None, "failure": failure, "phase_reached": "done",
                           "inference_ms": 100.0 + n, "pose_generation_ms": 400.0 + n, "ik_ms": 3.0, "grasp_rank": 0,
                           "grasps_detected": 3, "calibration_method": "corners+depth", "sim_time_s": 20.0,
                           "wall_time_s": 4.0 + n / 10}
                    spec = {"object": obj, "pose": pose, "gdp": gdp, "trial": t, "seed": 1000 + n, "approach": "vertical"}
                    store.add("niryo", key, spec, rec)
                    if failure != "marker_not_found":
                        img = np.full((120, 160, 3), 40 * (n % 6), np.uint8)
                        cv2.rectangle(img, (40, 30), (120, 90), (0, 0, 255), 2)
                        cv2.imwrite(str(run / "images" / f"{key.replace('/', '_')}.png"), img)
                    records.append(rec)
                    n += 1
    store.close()
    return records


def _visuomotor_store(run: Path, flip=()) -> list[dict]:
    """Two campaigns of 10 trials; `flip`: trial numbers whose outcome is the other one."""
    store = ResultsStore(run / "results.sqlite")
    records = []
    for method in ("ctr", "gpd"):
        camp = f"visuomotor/single/{method}/clean"
        store.register(camp, {"format": 2, "scenario": "single", "method": method, "iterations": 75,
                              "motion_noise": False, "trial0_seed": 5, "versions": {"controller": 3},
                              "controller": {"gain": 0.2}})
        for t in range(10):
            ok = (t % 3 != 0) != (t in flip)
            rec = {"key": f"single/{method}/clean/{t:04d}", "scenario": "single", "method": method, "trial": t,
                   "seed": 5 + t, "iterations": 75, "motion_noise": False, "weights": None, "objects": ["box_01"],
                   "success": ok, "held": "box_01" if ok else None,
                   "lifts": {"box_01": {"rise_m": 0.1 if ok else 0.0, "fingers_touching": 2 if ok else 0}},
                   "gripper_q": 0.02 if ok else 0.01, "gripper_q_closed": 0.02 if ok else 0.0,
                   "failure": None if ok else "not_lifted", "init_distance_m": 0.05 + t / 1000,
                   "final_distance_m": 0.01 + t / 1000, "iterations_run": 50 + t, "stop": "distance", "sim_s": 9.0,
                   "sim_wall_s": 1.0, "wall_s": 1.5}
            store.add(camp, rec["key"], {k: rec[k] for k in ("scenario", "method", "trial", "seed", "iterations",
                                                              "motion_noise", "weights")}, rec)
            records.append(rec)
    store.close()
    return records


@pytest.fixture(scope="module")
def pages(tmp_path_factory):
    """The two pages (built once): Niryo, and visuomotor compared with a second run."""
    root = tmp_path_factory.mktemp("report")
    (root / "niryo").mkdir()
    (root / "vm").mkdir()
    (root / "vm2").mkdir()
    niryo = _niryo_store(root / "niryo")
    vm = _visuomotor_store(root / "vm")
    _visuomotor_store(root / "vm2", flip=(0, 1))  # trial 0 won (failed here), trial 1 lost
    assert main(["report", str(root / "niryo"), "--replays", "0", "--gallery", "0"]) == 0
    assert main(["report", str(root / "vm"), "--compare", str(root / "vm2"), "--replays", "0", "--gallery", "0",
                 "--out", str(root / "vm" / "page.html")]) == 0
    return {"niryo": (root / "niryo" / "report.html", niryo), "visuomotor": (root / "vm" / "page.html", vm)}


def test_the_page_is_self_contained(pages):
    for path, _ in pages.values():
        text = path.read_text()
        assert "http://" not in text.replace("http://www.w3.org", "") and "https://" not in text  # nothing fetched
        assert "<img src=\"data:image/png;base64," in text  # the figures inline
    niryo = pages["niryo"][0].read_text()
    assert "Table 1: perpendicular GDP" in niryo and "gsr, perpendicular" in niryo
    assert "0123456789abcdef" in niryo  # the weights' SHA-256 from the stored config
    assert "no detection image: the marker was not found" in niryo
    vm = pages["visuomotor"][0].read_text()
    assert "Compared with another run" in vm and "single/ctr/clean/0000" in vm


# ---- in the browser ------------------------------------------------------------------------------
def _browser():
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.options import Options
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        pytest.skip("selenium is not installed (pip install -e '.[test]')")
    chromium = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    driver = shutil.which("chromedriver")
    if not chromium or not driver:
        pytest.skip("no chromium / chromedriver on PATH (Debian: apt-get install -y chromium chromium-driver; "
                    ".ci/run installs them)")
    opts = Options()
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1400,1000"):
        opts.add_argument(a)
    opts.binary_location = chromium
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(options=opts, service=Service(driver))


@pytest.fixture(scope="module")
def browser():
    d = _browser()
    yield d
    d.quit()


def _open(browser, path: Path):
    browser.get(path.resolve().as_uri())
    errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert not errors, f"console errors: {errors}"
    tables = browser.execute_script("return document.querySelectorAll('table').length")
    rows = browser.execute_script("return document.querySelector('div.trials tbody').rows.length")
    images = browser.execute_script(
        "return Array.from(document.images).map(i => [i.complete && i.naturalWidth > 0, i.alt])")
    return tables, rows, images


def _visible_keys(browser) -> list[str]:
    return browser.execute_script(
        "return Array.from(document.querySelector('div.trials tbody').rows).map(r => r.cells[0].textContent)")


@pytest.mark.parametrize("system", ["niryo", "visuomotor"])
def test_page_renders_in_chromium_and_the_filter_works(pages, browser, system, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    path, records = pages[system]
    tables, rows, images = _open(browser, path)
    shot = tmp_path / f"{system}.png"
    browser.save_screenshot(str(shot))
    assert shot.stat().st_size > 10_000
    assert tables >= 4 and rows == len(records)
    assert images and all(ok for ok, _ in images), f"images not rendered: {[a for ok, a in images if not ok]}"
    count = browser.find_element(By.CSS_SELECTOR, "div.trials .count")
    assert count.text == f"{len(records)} of {len(records)} trials"

    box = browser.find_element(By.CSS_SELECTOR, "div.trials input.filter")
    word, want = ("sphere", [r["key"] for r in records if r["object"] == "sphere"]) if system == "niryo" else \
        ("gpd failed", [r["key"] for r in records if r["method"] == "gpd" and not r["success"]])
    box.send_keys(word)
    assert sorted(_visible_keys(browser)) == sorted(want)
    assert count.text == f"{len(want)} of {len(records)} trials"
    box.clear()
    box.send_keys(" ")  # an input event: every row again
    assert len(_visible_keys(browser)) == len(records)

    # a drop-down facet, then a sort by clicking a heading (twice: the other way)
    facet_label = "failure"
    sel = browser.find_element(By.XPATH, f"//div[@class='trials']//label[starts-with(normalize-space(.), "
                                         f"'{facet_label}')]/select")
    value = "slipped_on_lift" if system == "niryo" else "not lifted"
    Select(sel).select_by_visible_text(value)
    shown = _visible_keys(browser)
    kind = (lambda r: r["failure"]) if system == "niryo" else (lambda r: "not lifted" if not r["success"] else "")
    assert sorted(shown) == sorted(r["key"] for r in records if kind(r) == value) and shown
    Select(sel).select_by_visible_text("all")
    head = browser.find_element(By.XPATH, "//div[@class='trials']//thead//th[normalize-space(.)='key']")
    head.click()
    assert _visible_keys(browser) == sorted(r["key"] for r in records)
    head.click()
    assert head.get_attribute("aria-sort") == "descending"
    assert _visible_keys(browser) == sorted((r["key"] for r in records), reverse=True)
    if system == "visuomotor":
        won = browser.execute_script("return Array.from(document.querySelectorAll('table.compare td .won'))"
                                     ".map(e => e.textContent)")
        lost = browser.execute_script("return Array.from(document.querySelectorAll('table.compare td .lost'))"
                                      ".map(e => e.textContent)")
        assert won == ["1", "1"] and lost == ["1", "1"]  # per campaign: trial 0 won, trial 1 lost
        link = browser.find_element(By.CSS_SELECTOR, "table.compare a.find")
        link.click()  # a key in the comparison finds its trial in the table
        assert _visible_keys(browser) == [link.text]
    assert not [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]


# ---- the weights a Niryo page re-simulates with ----------------------------------------------------
def test_niryo_page_finds_the_campaigns_weights_or_re_simulates_nothing(pages, tmp_path, monkeypatch):
    from drake_grasp.core.weights import weights_sha256
    from drake_grasp.niryo import report_page, trial
    from drake_grasp.niryo.detector import DEFAULT_WEIGHTS

    # the fixture's SHA-256 is no file's: nothing re-simulated, and the page says so
    text = pages["niryo"][0].read_text()
    assert "no file in models/" in text and "0123456789abcdef" in text and "no trial was re-simulated" in text
    # the shipped file's SHA-256 finds it in models/; another file's needs --weights, checked by content
    assert report_page.campaign_weights({"grconvnet_sha256": weights_sha256(DEFAULT_WEIGHTS)})[0] == str(DEFAULT_WEIGHTS)
    other = tmp_path / "mine.pt"
    other.write_bytes(b"not the shipped weights")
    config = {"grconvnet_sha256": weights_sha256(other)}
    assert report_page.campaign_weights(config)[0] is None
    assert report_page.campaign_weights(config, other)[0] == str(other)
    assert f"--weights {other}" in report_page._command(config, "runs/x", str(other))
    assert "--weights" not in report_page._command(config, "runs/x", str(DEFAULT_WEIGHTS))
    # a re-simulation runs the model of the file it is given, not the shipped one
    seen = {}
    monkeypatch.setattr(trial, "default_model", lambda weights=None, **_: seen.setdefault("weights", weights))
    monkeypatch.setattr(trial, "run_niryo_trial", lambda spec, model=None, **_: seen.update(model=model) or
                        type("R", (), {"to_dict": lambda self: {}})())
    report_page.resimulate({"object": "cube", "pose": 0, "gdp": "perpendicular", "trial": 0, "seed": 1,
                            "approach": "vertical"}, weights=str(other))
    assert seen == {"weights": str(other), "model": str(other)}


# ---- errors: one `error:` line, exit 2 -----------------------------------------------------------
def test_errors_are_one_line(tmp_path, capsys, pages):
    (tmp_path / "empty").mkdir()
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "results.sqlite").write_text("not a database" * 100)
    niryo_dir = pages["niryo"][0].parent
    vm_dir = pages["visuomotor"][0].parent
    cases = [
        (["report", str(tmp_path / "nowhere")], "no such folder"),
        (["report", str(tmp_path / "empty")], "no results.sqlite"),
        (["report", str(tmp_path / "junk")], "not a usable results database"),
        (["report", str(niryo_dir), "--out", str(tmp_path / "no" / "such" / "page.html")], "does not exist"),
        (["report", str(niryo_dir), "--out", str(tmp_path)], "is a folder"),
        (["report", str(niryo_dir), "--compare", str(vm_dir)], "same system"),
        (["report", str(niryo_dir), "--weights", str(tmp_path / "none.pt")], "no such file"),
        (["report", str(niryo_dir), "--weights", str(tmp_path / "junk" / "results.sqlite")], "0123456789abcdef"),
        (["report", str(vm_dir), "--weights", str(tmp_path / "junk" / "results.sqlite")], "visuomotor store"),
    ]
    for argv, words in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and words in err[0], (argv, err)


# ---- a real trial: the replay's outcome is the stored one ----------------------------------------
def test_replay_of_a_stored_trial_has_its_stored_outcome(tmp_path):
    from drake_grasp.core.report_page import open_store
    from drake_grasp.visuomotor.report_page import resimulate
    from drake_grasp.visuomotor.trial import campaign_name, run_campaign, visuomotor_specs

    specs = visuomotor_specs("single", "gpd", 1, seed=0)
    [stored] = run_campaign(specs, tmp_path, workers=0, progress=False)
    camp = campaign_name("single", "gpd", False)
    store = open_store(tmp_path)
    identity, [(_, spec, _, _)] = store.config(camp), store.rows(camp)
    store.close()
    html = tmp_path / "replay.html"
    again, image, _ = resimulate(tmp_path, camp, identity, json.loads(spec), stored, record_html=html)
    assert again["success"] == stored["success"] and again["failure"] == stored["failure"]
    assert again["final_distance_m"] == pytest.approx(stored["final_distance_m"], abs=1e-9)
    assert html.stat().st_size > 100_000 and "meshcat" in html.read_text()[:200_000].lower()
    assert image.shape[0] > 100 and image.dtype == np.uint8
