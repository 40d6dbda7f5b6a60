"""What the studies that time variants of the kernels in one process share (not part of the package).

A pipeline looks its kernels up at every launch, so a variant that changes how programs build (extra
defines, an edited source behind them) has to be switched on before each call of its pipeline, not only
while the pipeline is built: timed with the switch undone, every variant runs the default build (what
studies/gathers.py once did; docs/PERFORMANCE.md, "Hardware gathers on AVX2", the note).
:func:`build_with` is that switch; :func:`time_interleaved` calls each variant's switch before each
call of its pipeline.
"""

from __future__ import annotations

from typing import Callable, Hashable

from ibao_cl.runtime import Runtime


def build_with(rt: Runtime, extra: dict | None = None) -> None:
    """Make ``rt`` build and look up every program with the ``extra`` defines added (None or empty: the
    runtime's own options again).  This runtime object only."""
    vars(rt).pop("build_options", None)
    if extra:
        build_options = Runtime.build_options.__get__(rt)
        rt.build_options = lambda defines: build_options({**defines, **extra})


def time_interleaved(runs: dict[Hashable, tuple[Callable[[], None], Callable[[], list]]],
                     rounds: int) -> dict[Hashable, list[list[tuple[float, float]]]]:
    """Time ``runs`` (key -> (switch, enqueue)) in ``rounds`` interleaved rounds: each round calls every
    run's switch, then its enqueue, and waits for its last event.  Returns key -> per round, each pass's
    (start, end) in ms (its OpenCL event's profile)."""
    times: dict = {key: [] for key in runs}
    for _ in range(rounds):
        for key, (switch, enqueue) in runs.items():
            switch()
            events = enqueue()
            events[-1].wait()
            times[key].append([(e.profile.start * 1e-6, e.profile.end * 1e-6) for e in events])
    return times


def pass_ms(round_: list[tuple[float, float]]) -> list[float]:
    """Each pass's device time in one round of :func:`time_interleaved`, ms."""
    return [end - start for start, end in round_]


def span_ms(round_: list[tuple[float, float]]) -> float:
    """One round's device time from its first pass's start to its last pass's end, ms."""
    return round_[-1][1] - round_[0][0]
