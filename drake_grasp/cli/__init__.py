"""drake-grasp: the command line (argument parsing and printing only)."""

from drake_grasp.cli.app import main  # noqa: F401
