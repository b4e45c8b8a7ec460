"""drake-grasp: the command line (argument parsing and printing only)."""

from drake_grasp.cli.main import main  # noqa: F401
