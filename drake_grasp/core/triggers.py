"""The pipeline's perception stages run once per trial, each when the stage before it is done."""

from __future__ import annotations

import time


def run_once_when_triggered(context, state, state_index: int, trigger_port, compute) -> None:
    """In an unrestricted update: on the first tick where `trigger_port` exceeds 0.5, store
    compute(context) (a result with `ran` and `wall_s` fields) in abstract state `state_index`,
    with the wall-clock span of the computation; later ticks leave it alone."""
    if context.get_abstract_state(state_index).get_value().ran or trigger_port.Eval(context)[0] <= 0.5:
        return
    t0 = time.perf_counter()
    result = compute(context)
    result.wall_s = (t0, time.perf_counter())
    state.get_mutable_abstract_state(state_index).set_value(result)
