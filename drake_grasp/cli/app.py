"""drake-grasp: the command line. One sub-command tree per system; every sub-command takes --json,
which makes the last line of stdout one JSON object.

    drake-grasp demo                                   the main job (the Niryo pipeline, one trial per object)
    drake-grasp pick | calibrate | capture | detect    the Niryo cell, one step at a time
    drake-grasp experiment niryo|visuomotor ...        a protocol (resumable SQLite store)
    drake-grasp dataset|train|eval grconvnet|visuomotor ...
    drake-grasp plot RUN_DIR                           figures and tables of a campaign folder
    drake-grasp assets [--check]                       regenerate sdf/
    drake-grasp object add|list|show|check             the object library: your own meshes and models
    drake-grasp holds build visuomotor --out DIR       ground truth that holds: every grasp run in physics

Errors of the user's making (a flag, a file, a field) print one `error: ...` line and exit 2; an
unexpected failure prints one line and where its traceback was written.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import traceback
from pathlib import Path

from drake_grasp.cli import holds, niryo, objects, report, visuomotor
from drake_grasp.cli.common import _emit
from drake_grasp.core.errors import DrakeGraspError
from drake_grasp.core.store import Interrupted


def _has_visuomotor(run_dir) -> bool:
    from drake_grasp.core.store import ResultsStore, StoreError

    path = Path(run_dir) / "results.sqlite"
    if not path.exists():
        return False
    try:
        store = ResultsStore(path)
    except StoreError:
        return False
    try:
        return any(c.startswith("visuomotor/") for c in store.campaigns())
    finally:
        store.close()


def cmd_plot(args) -> int:
    """Figures and tables of a campaign folder, of whichever system ran it."""
    return (visuomotor.cmd_plot if _has_visuomotor(args.run_dir) else niryo.cmd_plot)(args)


def cmd_assets(args) -> int:
    from drake_grasp.core import assets

    return assets.main(["--check"] if args.check else [])


class Parser(argparse.ArgumentParser):
    """A bad flag or value is one line (argparse prints the whole usage before it): the command,
    the flag and the value, and where the options are listed. Sub-command parsers inherit this."""

    def error(self, message):
        self.exit(2, f"error: {self.prog}: {message} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(prog="drake-grasp", description="Vision-based grasping in Drake, judged by physics.")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    niryo.add_commands(sub)
    objects.add_commands(sub)
    holds.add_commands(sub)

    for name, help_, systems in (
        ("experiment", "run an experimental protocol", (niryo.add_experiment, visuomotor.add_experiment)),
        ("dataset", "generate a training dataset", (niryo.add_dataset, visuomotor.add_dataset)),
        ("train", "train a network", (niryo.add_train, visuomotor.add_train)),
        ("eval", "evaluate a network on held-out data", (niryo.add_eval, visuomotor.add_eval)),
    ):
        p = sub.add_parser(name, help=help_, description=f"{help_}; `drake-grasp {name} SYSTEM --help` lists its options")
        kinds = p.add_subparsers(dest="kind", required=True, metavar="SYSTEM")
        for add in systems:
            add(kinds)

    pl = sub.add_parser("plot", help="plots and tables of a campaign folder (either system)")
    pl.add_argument("run_dir")
    pl.add_argument("--json", action="store_true")
    pl.set_defaults(func=cmd_plot)
    report.add_command(sub)

    a = sub.add_parser("assets", help="regenerate the models in sdf/ (or --check they are current)")
    a.add_argument("--check", action="store_true")
    a.set_defaults(func=cmd_assets)
    return ap


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:  # --help (0) or a bad flag (2, its one line already printed)
        return int(e.code or 0)
    try:
        return args.func(args)
    except Interrupted as e:  # Ctrl-C or SIGTERM mid-campaign: what is stored, and how to go on
        print(e, file=sys.stderr)
        return 130
    except DrakeGraspError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # a bug, not the user's input: one line, and the traceback in a file
        log = Path(tempfile.gettempdir()) / "drake-grasp-error.log"
        try:
            log.write_text(traceback.format_exc())
            where = f"; traceback in {log}"
        except OSError:
            where = ""
        print(f"error: unexpected {type(e).__name__}: {e}{where}", file=sys.stderr)
        return 1


__all__ = ["main", "build_parser", "_emit"]

if __name__ == "__main__":
    sys.exit(main())
