"""The examples run and do what they say."""

import importlib.util
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_scripted_pick_example():
    outcome = load("scripted_pick").main(["--object", "cube"])
    assert outcome.success and outcome.completed


def test_niryo_pipeline_example():
    record = load("niryo_pipeline").main(["--object", "cube"])
    assert record.success and record.completed, record


def test_visuomotor_example():
    # the oracle cost: the example runs without trained weights and must reach a true grasp
    record = load("visuomotor_grasp").main(["--method", "oracle", "--seed", "1"])
    assert record["success"], record["lifts"]
    assert record["stop"] == "distance"
