"""drake-grasp report RUN_DIR: a campaign folder as one self-contained HTML page (of whichever
system ran it), with its replays in a folder beside it."""

from __future__ import annotations

import sys
from pathlib import Path

from drake_grasp.cli.common import _emit, nonnegative
from drake_grasp.core import report_page as rp


def cmd_report(args) -> int:
    store = rp.open_store(args.run_dir)  # a missing or non-store RUN_DIR: ReportError, before any work
    try:
        system = rp.store_system(store)
    finally:
        store.close()
    if system is None:
        raise rp.ReportError(f"{args.run_dir}: its results.sqlite holds no Niryo or visuomotor campaign")
    out = rp.check_writable(args.out or Path(args.run_dir) / "report.html")
    if args.compare is not None:
        other = rp.open_store(args.compare)
        try:
            other_system = rp.store_system(other)
        finally:
            other.close()
        if other_system != system:
            raise rp.ReportError(f"--compare {args.compare}: a {other_system or 'empty'} store, and {args.run_dir} is a "
                                 f"{system} one; compare two runs of the same system")
    extra = {}
    if system == "niryo":
        from drake_grasp.niryo.report_page import build

        extra["weights"] = args.weights
    else:
        if args.weights is not None:
            raise rp.ReportError(f"--weights {args.weights}: GR-ConvNet's weights for a Niryo campaign, and "
                                 f"{args.run_dir} is a visuomotor store (its networks are found by the SHA-256s "
                                 f"it stores)")
        from drake_grasp.visuomotor.report_page import build
    info = build(args.run_dir, out, replays=args.replays, gallery=args.gallery, compare=args.compare,
                 log=(lambda m: None) if args.json else (lambda m: print(m, file=sys.stderr, flush=True)), **extra)
    differ = [r["key"] for r in info["resimulated"] if not r["same_outcome"]]
    print(f"wrote {info['out']} ({info['bytes'] / 1e6:.2f} MB, {info['seconds']:.0f} s; "
          f"{len(info['resimulated'])} trials re-simulated, {len(info['replays'])} replays"
          + (f"; {len(differ)} re-simulated outcomes differ from the stored ones: {', '.join(differ)}" if differ else "")
          + ")")
    _emit(args, info)
    return 0


def add_command(sub) -> None:
    r = sub.add_parser("report", help="one HTML page of a campaign folder (either system)",
                       description="A self-contained HTML page of a campaign folder: config and provenance, the "
                                   "tables beside the source's numbers, the figures, a sortable trials table, a "
                                   "failure gallery and Meshcat replays (files beside the page).")
    r.add_argument("run_dir", help="the campaign folder (holding results.sqlite)")
    r.add_argument("--out", default=None, help="the HTML file (default RUN_DIR/report.html); replays go to a folder "
                   "beside it (report.html -> report_replays/)")
    r.add_argument("--compare", metavar="OTHER_RUN", default=None,
                   help="another campaign folder of the same system: both side by side, scene by scene")
    r.add_argument("--replays", type=nonnegative, default=3,
                   help="Meshcat replays of failed trials, re-simulated from their stored seeds (default 3; 0: none)")
    r.add_argument("--gallery", type=nonnegative, default=24,
                   help="at most this many trials re-simulated for gallery images the store lacks (default 24; 0: "
                        "none, the gallery then lists the trials and shows only stored images)")
    r.add_argument("--weights", metavar="FILE", default=None,
                   help="a Niryo campaign's GR-ConvNet weights, for its re-simulations, when no file in models/ has "
                        "the SHA-256 the campaign stored (checked against it); without one such a page re-simulates "
                        "nothing and says so")
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=cmd_report)
