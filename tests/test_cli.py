"""The command line: one sub-command tree per system, and the one error path."""

import pytest

from drake_grasp.cli.app import build_parser, main
from drake_grasp.core.errors import DrakeGraspError


def help_text(capsys, argv) -> str:
    with pytest.raises(SystemExit) as e:
        build_parser().parse_args(argv + ["--help"])
    assert e.value.code == 0
    return capsys.readouterr().out


def test_each_system_shows_only_its_own_options(capsys):
    niryo = help_text(capsys, ["experiment", "niryo"])
    visuomotor = help_text(capsys, ["experiment", "visuomotor"])
    assert "--gdps" in niryo and "--approach" in niryo
    assert "--method" not in niryo and "--motion-noise" not in niryo
    assert "GR-ConvNet weights" in niryo and "cost network" in visuomotor  # each its own --weights
    assert "--method" in visuomotor and "--motion-noise" in visuomotor
    assert "--gdps" not in visuomotor and "--approach" not in visuomotor
    assert "--fp32" in help_text(capsys, ["train", "grconvnet"])
    assert "--fp32" not in help_text(capsys, ["train", "visuomotor"])
    assert "--on-policy" in help_text(capsys, ["dataset", "visuomotor"])
    assert "--on-policy" not in help_text(capsys, ["dataset", "grconvnet"])


def test_defaults_follow_the_system():
    ap = build_parser()
    assert ap.parse_args(["experiment", "niryo"]).trials == 7
    assert ap.parse_args(["experiment", "visuomotor"]).trials is None  # the config's (400) unless given
    assert ap.parse_args(["train", "grconvnet", "--data", "d"]).batch_size == 8
    assert ap.parse_args(["train", "visuomotor", "--data", "d"]).batch_size == 256


def test_a_project_error_is_one_line_and_exit_2(monkeypatch, capsys):
    def boom(args):
        raise DrakeGraspError("scenario.yaml: field objects[0].xy: (5, 5) is off the table")

    monkeypatch.setattr("drake_grasp.cli.app.cmd_assets", boom)
    monkeypatch.setattr("drake_grasp.cli.app.build_parser", _parser_with(boom))
    assert main(["assets"]) == 2
    err = capsys.readouterr().err
    assert err == "error: scenario.yaml: field objects[0].xy: (5, 5) is off the table\n"


def test_a_bug_is_one_line_with_where_the_traceback_went(monkeypatch, capsys, tmp_path):
    def bug(args):
        raise KeyError("oops")

    monkeypatch.setattr("drake_grasp.cli.app.tempfile.gettempdir", lambda: str(tmp_path))
    monkeypatch.setattr("drake_grasp.cli.app.build_parser", _parser_with(bug))
    assert main(["assets"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: unexpected KeyError") and str(tmp_path) in err[0]
    assert "Traceback" in (tmp_path / "drake-grasp-error.log").read_text()


def _parser_with(func):
    real = build_parser

    def build():
        ap = real()
        ap.set_defaults(func=func)
        sub = next(a for a in ap._actions if a.dest == "command")
        sub.choices["assets"].set_defaults(func=func)
        return ap

    return build


def test_a_visuomotor_config_file_with_flags_laid_over_it(tmp_path, capsys, monkeypatch):
    from drake_grasp.visuomotor import trial

    seen = {}

    def fake_run_campaign(specs, out, **kw):  # the campaign itself is tested elsewhere
        seen["specs"] = specs
        return [{"key": s.key, "success": True, "final_distance_m": 0.01, "init_distance_m": 0.05} for s in specs]

    monkeypatch.setattr(trial, "run_campaign", fake_run_campaign)
    cfg = tmp_path / "study.yaml"
    cfg.write_text("method: gpd\ntrials: 3\ncontroller: {close_speed_m_s: 0.05}\n")
    assert main(["experiment", "visuomotor", "--config", str(cfg), "--scenario", "clutter", "--out", str(tmp_path / "o")]) == 0
    specs = seen["specs"]
    assert len(specs) == 3 and {(s.scenario, s.method) for s in specs} == {("clutter", "gpd")}
    assert specs[0].controller.close_speed_m_s == 0.05
    cfg.write_text("controller: {close_sped: 0.05}\n")
    assert main(["experiment", "visuomotor", "--config", str(cfg), "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "close_sped" in err[0], err


def test_the_demo_runs_and_a_second_demo_replaces_the_first(tmp_path, capsys):
    # the Quick start's main job, on one object: its in-process first trial and the campaign after it
    # register the same configuration, and a second run replaces the first's outputs
    out = tmp_path / "demo"
    assert main(["demo", "--objects", "cube", "--out", str(out)]) == 0
    assert "1/1 grasped, 1/1 completed" in capsys.readouterr().out
    assert main(["demo", "--objects", "cube", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "replacing the previous outputs" in captured.out and (out / "replay_cube.html").exists()


def test_experiment_niryo_runs_other_weights_and_records_them(tmp_path, capsys):
    """`experiment niryo --weights`: a campaign of another GR-ConvNet (here the shipped one with one
    weight nudged) records that file's SHA-256; a bad file or a non-GR-ConvNet detector is a
    one-line error before any trial."""
    import json

    import torch

    from drake_grasp.cli import main
    from drake_grasp.core.paths import DEFAULT_GRCONVNET
    from drake_grasp.core.store import ResultsStore
    from drake_grasp.core.weights import weights_sha256

    other = tmp_path / "other.pt"
    state = torch.load(DEFAULT_GRCONVNET, map_location="cpu")
    name = next(k for k, v in state.items() if v.dtype.is_floating_point)
    state[name] = state[name] * 1.0001
    torch.save(state, other)
    meta = json.loads(DEFAULT_GRCONVNET.with_suffix(".json").read_text())
    meta["weights_sha256"] = weights_sha256(other)  # as train_and_save pairs a new file with its JSON
    other.with_suffix(".json").write_text(json.dumps(meta))
    out = tmp_path / "run"
    argv = ["experiment", "niryo", "--objects", "cube", "--poses", "1", "--gdps", "perpendicular", "--trials", "1",
            "--workers", "1", "--out", str(out)]
    assert main(argv + ["--weights", str(other)]) == 0
    st = ResultsStore(out / "results.sqlite", readonly=True)
    assert st.config("niryo")["grconvnet_sha256"] == weights_sha256(other) != weights_sha256(DEFAULT_GRCONVNET)
    assert len(st.records("niryo")) == 1
    st.close()
    capsys.readouterr()
    for extra, words in ((["--weights", str(tmp_path / "missing.pt")], "--weights: "),
                         (["--weights", str(other), "--detector", "geometric"], "but --detector is geometric"),
                         (["--view", "fit", "--detector", "geometric"], "--view fit: GR-ConvNet's crop"),
                         (["--ranking", "quality", "--detector", "geometric"], "--ranking quality: GR-ConvNet's decoder"),
                         (["--grasp-height", "top", "--detector", "geometric"], "--grasp-height top: GR-ConvNet's grasps")):
        assert main(argv[:-1] + [str(tmp_path / "bad")] + extra) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and words in err[0], err
        assert not (tmp_path / "bad" / "results.sqlite").exists()
    # a resume with the shipped weights is another campaign: refused, naming the key
    assert main(argv + ["--resume"]) == 2
    assert "grconvnet_sha256" in capsys.readouterr().err
    # so is one with the other decoder ranking (the campaign records it under "trial")
    assert st_ranking(out) == "quality_x_angle_certainty"
    assert main(argv + ["--weights", str(other), "--ranking", "quality", "--resume"]) == 2
    assert "trial" in capsys.readouterr().err


def st_ranking(out):
    from drake_grasp.core.store import ResultsStore

    st = ResultsStore(out / "results.sqlite", readonly=True)
    try:
        return st.config("niryo")["trial"]["ranking"]
    finally:
        st.close()


@pytest.mark.parametrize("system", ["grconvnet", "visuomotor"])
def test_a_resumed_training_records_its_command_without_resume_or_an_abbreviation_of_it(system):
    from drake_grasp.cli.common import training_command

    base = ["train", system, "--data", "d", "--out", "w.pt", "--epochs", "2"]
    for flag in ("--resume", "--resu", "--res"):
        assert build_parser().parse_args(base + [flag]).resume  # argparse takes the abbreviation for --resume
        assert training_command(base + [flag]) == "drake-grasp " + " ".join(base)
    assert training_command(base + ["--seed", "3"]) == "drake-grasp " + " ".join(base + ["--seed", "3"])
