"""The trace switches as every host module passes them to a kernel (kernels/common.h, "global loads and fetch tracing").

A traced launch takes a ``trace`` buffer of ``TRACE_STRIDE`` uint32 slots per
work-item (``ibao_cl.profiler.trace`` allocates and decodes it), or a
:class:`TraceBuffer` that also asks for the kernel's load record
(``IBAO_RECORD_LOADS``, a test switch), written after the slots.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TraceBuffer:
    """A trace buffer; with ``record_loads`` it also holds ``TRACE_STRIDE + 1`` load-record words per work-item."""

    buffer: object  #: pyopencl.Buffer
    record_loads: bool = False


def trace_switches(defines: dict, trace, stride: int) -> tuple:
    """Add the trace switches for ``trace`` (None: untraced) to ``defines``; return the kernel arguments they add."""
    if trace is None:
        return ()
    record = isinstance(trace, TraceBuffer) and trace.record_loads
    defines.update(IBAO_TRACE=1, TRACE_STRIDE=stride, IBAO_RECORD_LOADS=int(record))
    return (trace.buffer if isinstance(trace, TraceBuffer) else trace,)
