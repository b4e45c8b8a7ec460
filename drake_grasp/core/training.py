"""What both trainers share (niryo.train, visuomotor.costtogo): when a run ends before its last epoch."""

from __future__ import annotations


def check_stop_after(stop_after: int | None, epochs: int) -> None:
    """A trainer's `stop_after`: end after that epoch of the `epochs`-long schedule, whose learning
    rate still follows `epochs` (what a minutes budget did, repeated on any machine). ValueError
    unless None or 1 .. epochs."""
    if stop_after is not None and not 1 <= stop_after <= epochs:
        raise ValueError(f"--stop-after {stop_after}: must be an epoch of the schedule, 1 to --epochs {epochs}")


def early_stop(epoch: int, epochs: int, minutes: float, max_minutes: float | None, stop_after: int | None) -> str | None:
    """Why the run ends after `epoch` (1-based) with `minutes` spent, before its last epoch: the
    --stop-after epoch, or a next epoch that would pass the --max-minutes budget; None to go on."""
    if epoch >= epochs:
        return None
    if stop_after and epoch >= stop_after:
        return f"stopping after epoch {epoch} of the {epochs}-epoch schedule (--stop-after)"
    if max_minutes and minutes * (epoch + 1) / epoch > max_minutes:
        return f"stopping: the next epoch would pass the {max_minutes} min budget"
    return None
