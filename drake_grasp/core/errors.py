"""The project's errors: one base class, so the command line can turn any of them into one line."""

from __future__ import annotations


class DrakeGraspError(Exception):
    """A problem with the user's input or files (named in the message), not a bug."""


class WeightsError(DrakeGraspError, RuntimeError):
    """A weights file (or the JSON beside it) is missing, unreadable or of another network."""


# What Drake says when a discrete contact solve diverges: SAP's "failed to converge", and the NaN
# checks of the solver's line search and of SceneGraph's pose inputs. A trial or a hold test that
# raises one of these is run again at a finer plant step; any other RuntimeError is a bug.
DIVERGENCE_MARKS = ("failed to converge", "NaN", "non-finite")


def is_divergence(error: BaseException) -> bool:
    """Whether an exception is Drake's contact solve diverging (a RuntimeError with one of
    DIVERGENCE_MARKS), not a bug. The project's own errors never are, whatever their text."""
    if not isinstance(error, RuntimeError) or isinstance(error, DrakeGraspError):
        return False
    return any(m in str(error) for m in DIVERGENCE_MARKS)
