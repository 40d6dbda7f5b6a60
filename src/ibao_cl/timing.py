"""Device time of enqueued work from OpenCL profiling events (the queue profiles every command)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Timing:
    """Device milliseconds of repeated runs, warm-up excluded."""

    samples_ms: tuple[float, ...]

    @property
    def median_ms(self) -> float:
        return float(np.median(self.samples_ms))

    @property
    def min_ms(self) -> float:
        return float(np.min(self.samples_ms))

    @property
    def max_ms(self) -> float:
        return float(np.max(self.samples_ms))

    def as_dict(self) -> dict:
        return {"median_ms": self.median_ms, "min_ms": self.min_ms, "max_ms": self.max_ms,
                "samples_ms": list(self.samples_ms)}


def span_ms(events) -> float:
    """Milliseconds from the start of the first event to the end of the last (waits for them)."""
    events = list(events)
    events[-1].wait()
    return (events[-1].profile.end - events[0].profile.start) * 1e-6


def measure(enqueue, *, repeats: int, warmup: int = 1) -> Timing:
    """Time ``enqueue()`` -- a function that enqueues work and returns its events in order.

    ``warmup`` runs first (program builds and first-touch costs are not
    counted), then ``repeats`` timed runs, each waited for before the next.
    """
    for _ in range(warmup):
        span_ms(enqueue())
    return Timing(tuple(span_ms(enqueue()) for _ in range(repeats)))


def measure_interleaved(enqueues, *, repeats: int, warmup: int = 1, progress=None) -> list[Timing]:
    """Time each of ``enqueues`` (as :func:`measure` does one) in interleaved rounds.

    Each runs ``warmup`` times first; then ``repeats`` rounds run every one
    once, in order, so that a slow stretch of a shared machine falls on all of
    them alike.  ``progress()``, if given, is called after each one's warm-up
    and after every timed run.
    """
    enqueues = list(enqueues)
    for enqueue in enqueues:
        for _ in range(warmup):
            span_ms(enqueue())
        if progress is not None:
            progress()
    samples = [[] for _ in enqueues]
    for _ in range(repeats):
        for enqueue, times in zip(enqueues, samples):
            times.append(span_ms(enqueue()))
            if progress is not None:
                progress()
    return [Timing(tuple(times)) for times in samples]
