"""The pipeline's perception stages run once per trial, each when the stage before it is done."""

from __future__ import annotations

import time

from pydrake.common.value import AbstractValue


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


def declare_result_state(system, initial, compute, period: float | None = None, triggered: bool = False,
                         trigger_period: float = 0.01) -> int:
    """In a LeafSystem's constructor: declares the abstract state that holds the system's one result
    (`initial` until it runs) and the events that store compute(context) there: every `period` s
    where period is set, and, where `triggered`, once, on the first tick of `trigger_period` where a
    new vector input port "trigger" exceeds 0.5 (run_once_when_triggered). Returns the state's
    index."""
    index = int(system.DeclareAbstractState(AbstractValue.Make(initial)))
    if period:
        def update(context, state):
            state.get_mutable_abstract_state(index).set_value(compute(context))

        system.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, update)
    if triggered:
        trigger = system.DeclareVectorInputPort("trigger", 1)
        system.DeclarePeriodicUnrestrictedUpdateEvent(
            trigger_period, 0.0, lambda context, state: run_once_when_triggered(context, state, index, trigger, compute))
    return index
