"""Bring your own object (core.mesh_import, core.library, `drake-grasp object ...`) and your own
detector (niryo.detectors): objects built by the tests themselves, every bad input a one-line error."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

from drake_grasp.cli import main  # noqa: E402
from drake_grasp.core import library  # noqa: E402
from drake_grasp.core.mesh_import import ImportOptions, ObjectImportError, content_hash  # noqa: E402
from drake_grasp.core.objects import ENV_OBJECTS_DIR, get_object  # noqa: E402

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.fixture
def lib(tmp_path, monkeypatch):
    d = tmp_path / "library"
    monkeypatch.setenv(ENV_OBJECTS_DIR, str(d))
    return d


def box_obj(path, size=(0.04, 0.05, 0.06)):
    trimesh.creation.box(extents=size).export(str(path))
    return path


def run_cli(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(rc, err, *words):
    assert rc == 2, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], lines[0]


def no_half_entries(lib: Path):
    if not lib.exists():
        return
    leftovers = [p.name for p in lib.rglob("*") if p.name.startswith(".tmp-")]
    assert not leftovers, leftovers


def test_import_a_box_mesh(tmp_path, lib):
    path = box_obj(tmp_path / "block.obj")
    meta = library.check(path, ImportOptions(density=500.0))
    assert meta["volume_m3"] == pytest.approx(0.04 * 0.05 * 0.06, rel=1e-6)
    assert meta["mass_kg"] == pytest.approx(500.0 * 0.04 * 0.05 * 0.06, rel=1e-6)
    assert meta["collision"] == "convex hull" and meta["rest_poses"] and meta["fits_gripper"]
    ixx = meta["mass_kg"] * (0.05**2 + 0.06**2) / 12
    assert meta["inertia"][0] == pytest.approx(ixx, rel=1e-6)
    assert all(p["turn_deg"] < 8 for p in meta["rest_poses"])
    assert not lib.exists()  # check has no side effects


def test_add_list_show_and_use_everywhere(tmp_path, lib, capsys):
    path = box_obj(tmp_path / "block.obj")
    rc, out, err = run_cli(capsys, "object", "add", str(path), "--name", "block", "--mass", "0.08", "--mu", "0.5",
                           "--json")
    assert rc == 0, err
    meta = json.loads(out.strip().splitlines()[-1])
    assert meta["mass_kg"] == pytest.approx(0.08) and meta["mu"] == 0.5
    model = get_object("block")
    assert model.mass() == pytest.approx(0.08) and model.rest_poses
    assert model.contains(np.zeros((1, 3)))[0] and not model.contains(np.array([[0.1, 0, 0]]))[0]
    rc, out, _ = run_cli(capsys, "object", "list")
    assert rc == 0 and "block:" in out
    png = tmp_path / "block.png"
    rc, out, err = run_cli(capsys, "object", "show", "block", "--out", str(png))
    assert rc == 0 and png.stat().st_size > 1000, err
    # the scenario, the station
    from drake_grasp.core.scenario import load_scenario, scenario_for_object
    from drake_grasp.core.station import make_station

    s = load_scenario(data="objects: [{name: block}]\ncamera: {enabled: false}\n")
    assert s.objects[0].name == "block"
    s = scenario_for_object("block")
    s.camera.enabled = False
    st = make_station(s)
    assert "block" in st.objects
    # a name clash with the entry and with the catalogue
    rc, _, err = run_cli(capsys, "object", "add", str(path), "--name", "block")
    assert_one_line_error(rc, err, "already has an entry")
    rc, _, err = run_cli(capsys, "object", "add", str(path), "--name", "cube")
    assert_one_line_error(rc, err, "catalogue")
    no_half_entries(lib)


def test_scenario_file_entry_and_cache(tmp_path, lib):
    from drake_grasp.core.scenario import load_scenario

    path = box_obj(tmp_path / "brick.stl")
    yaml_file = tmp_path / "scene.yaml"
    yaml_file.write_text("objects:\n  - {file: brick.stl, mass: 0.05}\ncamera: {enabled: false}\n")
    s = load_scenario(yaml_file)
    name = s.objects[0].name
    assert name.startswith("brick_") and get_object(name).mass() == pytest.approx(0.05)
    import time

    t0 = time.perf_counter()
    assert load_scenario(yaml_file).objects[0].name == name  # cached: no second import
    assert time.perf_counter() - t0 < 1.0
    box_obj(path, (0.04, 0.04, 0.05))  # a changed file is another import
    assert load_scenario(yaml_file).objects[0].name != name
    assert content_hash(path) != content_hash(path, ImportOptions(scale=2.0))


def test_sdf_and_urdf_models(tmp_path, lib):
    sdf = tmp_path / "can.sdf"
    sdf.write_text("""<?xml version="1.0"?><sdf version="1.9"><model name="can"><link name="body">
<inertial><mass>0.1</mass></inertial>
<collision name="c"><geometry><cylinder><radius>0.03</radius><length>0.08</length></cylinder></geometry></collision>
</link></model></sdf>""")
    meta = library.check(sdf)
    assert meta["mass_kg"] == pytest.approx(0.1)
    assert meta["volume_m3"] == pytest.approx(math.pi * 0.03**2 * 0.08, rel=0.02)
    mesh = box_obj(tmp_path / "part.ply", (0.03, 0.03, 0.07))
    urdf = tmp_path / "part.urdf"
    urdf.write_text(f"""<robot name="part"><link name="base"><inertial><mass value="0.06"/></inertial>
<collision><geometry><mesh filename="{mesh.name}"/></geometry></collision></link></robot>""")
    assert library.check(urdf)["mass_kg"] == pytest.approx(0.06)


def bad_inputs(tmp):
    tmp.mkdir(exist_ok=True)
    garbage = tmp / "garbage.stl"
    garbage.write_bytes(b"solid x\n\x00\xff garbage that no mesh reader makes triangles of \xfe\n" * 3)
    empty = tmp / "empty.obj"
    empty.write_text("# nothing\n")
    tube = trimesh.creation.cylinder(radius=0.02, height=0.05, sections=24)
    tube.update_faces(np.abs(tube.face_normals[:, 2]) < 0.5)  # no caps: two large holes
    tube.export(str(tmp / "open.obj"))
    flat = tmp / "flat.obj"
    # a closed tetrahedron whose four corners lie in one plane: watertight, no volume
    flat.write_text("v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0.05 0.05 0\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n")
    box_obj(tmp / "mm.obj", (40.0, 50.0, 60.0))
    box_obj(tmp / "big.obj", (0.12, 0.12, 0.12))
    two = tmp / "two.sdf"
    two.write_text('<sdf version="1.9"><model name="m"><link name="a"/><link name="b"/></model></sdf>')
    nocol = tmp / "nocol.sdf"
    nocol.write_text('<sdf version="1.9"><model name="m"><link name="a"><visual name="v"><geometry>'
                     "<box><size>0.1 0.1 0.1</size></box></geometry></visual></link></model></sdf>")
    return [
        (tmp / "missing.obj", ["no such file"]),
        (garbage, ["garbage.stl: "]),  # unreadable, or read as no triangles: either is said so
        (empty, ["empty"]),
        (tmp / "open.obj", ["not watertight"]),
        (flat, ["no volume"]),
        (tmp / "mm.obj", ["implausible", "--scale 0.001"]),
        (tmp / "big.obj", ["no graspable rest pose", "9 cm"]),
        (two, ["2 links"]),
        (nocol, ["no collision geometry"]),
    ]


@pytest.mark.parametrize("case", range(9))
def test_bad_input_is_one_line_and_writes_nothing(case, tmp_path, lib, capsys):
    path, words = bad_inputs(tmp_path / "in")[case]
    rc, _, err = run_cli(capsys, "object", "add", str(path), "--name", "thing")
    assert_one_line_error(rc, err, *words)
    assert not (lib / "thing").exists()
    no_half_entries(lib)
    with pytest.raises(ObjectImportError):
        library.check(path)


def test_unknown_object_and_detector_are_one_line(capsys, lib):
    rc, _, err = run_cli(capsys, "pick", "--object", "teapot")
    assert_one_line_error(rc, err, "unknown object")
    rc, _, err = run_cli(capsys, "experiment", "niryo", "--objects", "cube", "--detector", "nope", "--out", "/tmp/x_")
    assert_one_line_error(rc, err, "--detector")


def synthetic_view():
    """A 640x480 depth image of a table 0.4 m away with a 4 x 4 x 4 cm block at the centre."""
    from drake_grasp.core.camera import CameraModel

    cam = CameraModel(640, 480, 615.0, 615.0, 319.5, 239.5)
    depth = np.full((480, 640), 0.40, np.float32)
    half = int(0.02 * 615 / 0.36)
    depth[240 - half:240 + half, 320 - half:320 + half] = 0.36
    rgb = np.zeros((480, 640, 3), np.uint8)
    return rgb, depth, cam


def test_geometric_detector_finds_the_block():
    from drake_grasp.niryo.detectors import GraspDetectorProtocol, make_detector

    det = make_detector("geometric")
    assert isinstance(det, GraspDetectorProtocol)
    rgb, depth, cam = synthetic_view()
    grasps = det.detect(rgb, depth, cam, np.array([320.0, 240.0]))
    assert grasps
    g = grasps[0]
    half = 0.02 * 615 / 0.36  # on the block's top
    assert abs(g.rect.x - 320) < half and abs(g.rect.y - 240) < half
    assert g.depth_near == pytest.approx(0.36, abs=0.005) and g.depth_far == pytest.approx(0.40, abs=0.005)
    # the opening spans the block (4 cm) plus the jaw margin, in pixels at 0.36 m
    assert 0.04 * 615 / 0.36 < g.rect.width < 0.075 * 615 / 0.36


def test_user_detector_by_reference(monkeypatch):
    from drake_grasp.niryo.detectors import DetectorError, detector_identity, make_detector

    monkeypatch.syspath_prepend(str(EXAMPLES))
    det = make_detector("custom_detector:make_detector")
    rgb, depth, cam = synthetic_view()
    assert det.detect(rgb, depth, cam, [320, 240])
    assert detector_identity("custom_detector:make_detector")["name"] == "top_point"
    with pytest.raises(DetectorError):
        make_detector("custom_detector:nothing_here")


def test_visuomotor_objects_field_joins_the_identity_only_when_set(tmp_path, lib):
    from drake_grasp.visuomotor.config import VisuomotorConfig, campaign_identity
    from drake_grasp.visuomotor.trial import specs_of, trial_pool

    library.add(box_obj(tmp_path / "b.obj"), "block")
    base = campaign_identity(VisuomotorConfig(), 1, [])
    assert "objects" not in base and "object_sha256" not in base
    ident = campaign_identity(VisuomotorConfig(objects=("block", "cube")), 1, [])
    assert ident["object_sha256"]["block"] == get_object("block").sha256
    spec = specs_of(VisuomotorConfig(objects=("block",), trials=1))[0]
    assert set(trial_pool(spec.object_set)) == {"block@1"}
    with pytest.raises(ValueError, match="5 distinct"):
        VisuomotorConfig(scenario="clutter", objects=("block",)).validate()


@pytest.mark.slow
def test_pick_an_imported_mesh(tmp_path, lib):
    """The physics pick of a mesh made here (a bottle-like solid of revolution): lifted, held
    through the stability sweep, placed."""
    from drake_grasp.core.testobjects import bottle
    from drake_grasp.niryo.pick import run_pick

    path = tmp_path / "flask.obj"
    bottle().export(str(path))
    library.add(path, "flask", ImportOptions(mass=0.12))
    assert get_object("flask").rest_poses
    rec = run_pick("flask", 0, 0)
    assert rec.success and rec.completed, rec


def test_datasets_of_given_objects(tmp_path, lib, capsys):
    """`dataset grconvnet|visuomotor --objects`: the scenes hold only the given objects (a library
    entry and a catalogue object), the folder records them with the entry's content hash, and a
    resume with other objects, or after the entry changed, is refused before any scene."""
    from drake_grasp.niryo.dataset import dataset_info, find_samples
    from drake_grasp.visuomotor.dataset import load

    box_obj(tmp_path / "block.obj")
    rc, _, err = run_cli(capsys, "object", "add", str(tmp_path / "block.obj"), "--name", "block", "--mass", "0.08")
    assert rc == 0, err
    out = tmp_path / "grc"
    rc, _, err = run_cli(capsys, "dataset", "grconvnet", "--out", str(out), "--scenes", "3", "--seed", "1",
                         "--objects", "block", "cube", "--workers", "1")
    assert rc == 0, err
    info = dataset_info(out)
    assert info["objects"] == ["block", "cube"] and info["unseen_fraction"] == 0.0
    assert info["object_sha256"] == {"block": get_object("block").sha256}
    from drake_grasp.niryo.dataset import data_command

    assert data_command(out).endswith("--scenes 3 --seed 1 --objects block cube")  # what a model card cites
    samples = find_samples(out)
    assert len(samples) == 3
    seen = {k for s in samples for k in s.meta["objects"]}
    assert seen and seen <= {"block@1", "cube@1"}
    rc, _, err = run_cli(capsys, "dataset", "grconvnet", "--out", str(out), "--scenes", "4", "--seed", "1",
                         "--objects", "cube", "--workers", "1")
    assert_one_line_error(rc, err, "dataset.json", "objects")
    assert len(find_samples(out)) == 3

    vout = tmp_path / "vm"
    rc, _, err = run_cli(capsys, "dataset", "visuomotor", "--out", str(vout), "--images", "128", "--seed", "1",
                         "--objects", "block", "--workers", "1")
    assert rc == 0, err
    meta = json.loads((vout / "collection.json").read_text())
    assert meta["objects"] == ["block"] and meta["command"].endswith("--objects block")
    data = load(vout)
    assert len(data) == 128 and not data.unseen.any() and np.isfinite(data.cost).all()
    rc, _, err = run_cli(capsys, "dataset", "visuomotor", "--out", str(vout), "--images", "256", "--seed", "1",
                         "--workers", "1")
    assert_one_line_error(rc, err, "collection.json", "objects")
