"""What every sub-command shares: the --json line, number formatting, the one error path."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from drake_grasp.core.errors import DrakeGraspError
from drake_grasp.core.executor import check_workers


class UsageError(DrakeGraspError):
    """A flag or its value is wrong (the message names the flag and the value)."""


def _emit(args, summary: dict) -> None:
    if getattr(args, "json", False):
        print(json.dumps(summary))


def fmt(v):
    return "n/a" if v is None else f"{v:.1f}"


# ---- argument types: a bad value is argparse's one-line error naming the flag and the value ------
def _number(kind, lo=None, hi=None, lo_open=False, what=""):
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None
        if kind is float and not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise argparse.ArgumentTypeError(f"must be {'>' if lo_open else '>='} {lo}{what}, not {text}")
        if hi is not None and v > hi:
            raise argparse.ArgumentTypeError(f"must be <= {hi}{what}, not {text}")
        return v

    return parse


count = _number(int, lo=1)  # trials, scenes, images, epochs, workers...
seed = _number(int, lo=0, hi=2**32 - 1)
nonnegative = _number(int, lo=0)
positive = _number(float, lo=0.0, lo_open=True)
fraction = _number(float, lo=0.0, hi=0.9, lo_open=True)
# the plant's step: the contact model holds grasps at 1-10 ms (docs/niryo.md); beyond 50 ms nothing does
time_step = _number(float, lo=0.0, hi=0.05, lo_open=True, what=" s")


def checked_workers(workers: int, trials: int | None = None, args=None) -> int:
    """--workers against this machine's cores and memory (a warning line, or UsageError); with
    --executor ray on a cluster (--address or RAY_ADDRESS) the cluster's CPUs do the work, so only
    the count itself is checked."""
    if args is not None and getattr(args, "executor", "local") == "ray" and (
            getattr(args, "address", None) or os.environ.get("RAY_ADDRESS")):
        if workers < 1:
            raise UsageError(f"--workers must be >= 1, not {workers}")
        return workers
    try:
        n, warning = check_workers(workers, trials)
    except ValueError as e:
        raise UsageError(str(e)) from None
    if warning:
        print(f"warning: {warning}", file=sys.stderr)
    return n


def add_budget_args(parser) -> None:
    """--max-minutes and --stop-after, for the training commands."""
    parser.add_argument("--max-minutes", type=positive, default=None, help="stop before passing this budget (where "
                        "it stops depends on the machine's speed: the weights' JSON records the epochs run)")
    parser.add_argument("--stop-after", type=count, default=None, metavar="EPOCH",
                        help="end after this epoch of the --epochs schedule (the learning rate still follows "
                        "--epochs): repeats, on any machine, a run that --max-minutes stopped")


def add_executor_args(parser) -> None:
    """--executor local|ray and --address, for the commands that run campaigns."""
    parser.add_argument("--executor", choices=("local", "ray"), default="local",
                        help="local: --workers processes on this machine; ray: Ray tasks on a cluster "
                             "(docs/cluster.md; pip install -e '.[ray]')")
    parser.add_argument("--address", default=None, metavar="ADDR",
                        help="with --executor ray: the cluster's address (HOST:PORT; default RAY_ADDRESS, "
                             "else a local Ray instance with --workers CPUs)")


def executor_choice(args) -> dict:
    """{executor, address} for run_campaign from the parsed flags; --address without --executor ray
    is a UsageError, and so is --executor ray without ray installed (the one-line install hint)."""
    executor, address = getattr(args, "executor", "local"), getattr(args, "address", None)
    if address and executor != "ray":
        raise UsageError(f"--address {address}: needs --executor ray")
    if executor == "ray":
        from drake_grasp.core.executor_ray import require_ray

        require_ray()
    return {"executor": executor, "address": address}


def writable_file(path, flag: str) -> Path:
    """A file a command is about to write: its folder must exist and be writable, and it must not be
    a folder (checked before the work)."""
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{flag} {p}: is a folder; name a file")
    if not p.parent.is_dir():
        raise UsageError(f"{flag} {p}: the folder {p.parent} does not exist")
    if not os.access(p.parent, os.W_OK):
        raise UsageError(f"{flag} {p}: the folder {p.parent} is not writable")
    return p


def output_folder(path, flag: str = "--out") -> Path:
    """A folder a command writes into: not a file, creatable and writable (checked before the work;
    core.store.writable_folder, the check every campaign folder gets too)."""
    from drake_grasp.core.store import writable_folder

    return writable_folder(path, flag, UsageError)


def new_file(path, flag: str, force: bool) -> Path:
    """A file a command will write that must not silently replace an existing one (weights, a
    bundle): refused where it exists, unless --force."""
    p = writable_file(path, flag)
    if p.exists() and not force:
        raise UsageError(f"{flag} {p}: exists; pass --force to replace it (or name another file)")
    return p


def training_out(args) -> Path:
    """Before a `train` command reads any data: its --out, --init, --resume and --force agree, and
    an interrupted run's checkpoint (core.training.checkpoint_path) is neither lost nor taken for
    another's (UsageError naming the flags). Without --resume: --out must be new (or --force, which
    also discards the checkpoint). Returns the checkpoint's path."""
    from drake_grasp.core.training import checkpoint_path

    ckpt = checkpoint_path(args.out)
    if args.init and Path(args.init).resolve() == Path(args.out).resolve():
        raise UsageError(f"--init {args.init} is --out too: the run would write over the weights it starts "
                         "from (and the rounds they record); name another --out")
    if args.resume and args.force:
        raise UsageError("--resume goes on from the checkpoint that --force would discard: give one of them")
    if not args.resume:
        if ckpt.exists() and not args.force:
            raise UsageError(f"--out {args.out}: {ckpt} holds an interrupted run of it; --resume goes on from "
                             "there, --force starts again and replaces it")
        new_file(args.out, "--out", args.force)  # the shipped weights are the default --out: never replaced silently
        if args.force:
            ckpt.unlink(missing_ok=True)
    return ckpt


def training_command(argv: list[str] | None = None) -> str:
    """The command line a `train` command's weights record. A resumed run records the run's own
    command, so --resume is dropped, and so is any abbreviation of it argparse took for it
    (`--res`, `--resu`, ...): the weights of a run stopped and resumed read as one never stopped."""
    argv = sys.argv[1:] if argv is None else argv
    return "drake-grasp " + " ".join(a for a in argv if not (len(a) > 3 and "--resume".startswith(a)))
