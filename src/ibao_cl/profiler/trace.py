"""Fetch traces of the real kernels, built with the IBAO_TRACE switch (kernels/common.h).

A traced launch runs one pixel per work-item (the shape of a GPU dispatch)
with the modelled GPU's work-group size.  Each work-item writes the texel of
every fetch it performs to its own slots of a trace buffer, fetch k of the
kernel (its k-th fetch instruction, in program order) at slot k: work-item x
slot, no atomics, so the trace does not depend on the CPU's schedule, and a
trace row's ``fetch`` is its instruction -- one *request* of the replay is one
slot of the lanes of a wavefront that make that fetch.  The traced kernel
computes the same AO, bit for bit, as the untraced one.  With
``record_loads`` (a test switch) the kernel's load macros also record every
global load each work-item executes, in execution order: the tests check that
the two agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import methods
from ..errors import InputError
from ..frame import upload_frame
from ..tracing import TraceBuffer
from . import _jit
from ._jit import jit

#: dtype of a fetch trace: one row per fetch, sorted by (item, fetch).
TRACE_DTYPE = np.dtype([("item", "<i4"), ("fetch", "<i4"), ("x", "<i4"), ("y", "<i4"), ("buffer", "u1")])
UNUSED = np.uint32(0xFFFFFFFF)
#: The largest traced image: a trace word holds a column in 15 bits and a row in 13 (kernels/common.h, TEXEL_WORD).
MAX_TRACED_WIDTH, MAX_TRACED_HEIGHT = 2**15 - 1, 2**13 - 1


@dataclass
class TracedRun:
    """The trace and the output image of one traced launch."""

    trace: np.ndarray  #: structured, TRACE_DTYPE
    output: np.ndarray  #: (H, W) float32 AO; uint32 packed normals ("normals"); (depth, area) records ("ibao-surfels")
    global_size: tuple[int, int]
    local_size: tuple[int, int]
    texel_bytes: tuple[int, ...]  #: bytes per texel of each buffer the kernel reads (profiler.layout.BUFFER_NAMES)
    #: With ``record_loads``: every global load, TRACE_DTYPE rows whose ``fetch`` is the load's position in
    #: its work-item's execution order; else None.
    loads: np.ndarray | None = None


def decode_trace(slots: np.ndarray, stride: int) -> np.ndarray:
    """Structured rows from the raw trace buffer (``(items * stride,)`` uint32).

    The compiled engine writes the same rows in one pass over the slots (:func:`_decode_compiled`).
    """
    if _jit.enabled():
        return _decode_compiled(slots, stride)
    slots = slots.reshape(-1, stride)
    used = slots != UNUSED
    item, fetch = np.nonzero(used)  # row-major: sorted by (item, fetch)
    words = slots[item, fetch]
    out = np.empty(item.size, dtype=TRACE_DTYPE)
    out["item"], out["fetch"] = item, fetch
    out["x"] = words & np.uint32(0x7FFF)
    out["y"] = (words >> np.uint32(15)) & np.uint32(0x1FFF)
    out["buffer"] = words >> np.uint32(28)
    return out


@jit
def _decode_loop(slots, stride, unused, out):
    """Fill ``out`` with the used slots' rows, in slot order."""
    k = 0
    for i in range(slots.size):
        word = slots[i]
        if word != unused:
            row = out[k]
            row.item = i // stride
            row.fetch = i % stride
            row.x = word & 0x7FFF
            row.y = (word >> 15) & 0x1FFF
            row.buffer = word >> 28
            k += 1


def _decode_compiled(slots: np.ndarray, stride: int) -> np.ndarray:
    """:func:`decode_trace`'s rows: the used slots counted, then filled by one compiled pass."""
    slots = np.ascontiguousarray(slots.reshape(-1, stride), dtype=np.uint32).ravel()  # refused as NumPy refuses it
    out = np.empty(np.count_nonzero(slots != UNUSED), dtype=TRACE_DTYPE)
    _decode_loop(slots, np.int64(stride), UNUSED, out)
    return out


def trace_kernel(kernel: str, depth, camera, *, normals=None, ao=None, local_size=(8, 8), device=None, params=None,
                 record_loads: bool = False, **method_params) -> TracedRun:
    """Run one kernel traced and return its fetches and its output.

    Parameters
    ----------
    kernel : str
        A kernel of the registry (:data:`ibao_cl.methods.KERNELS`): "ssao-raw"
        (SSAO's sampling pass), "bilateral", "ibao" (plain, or "ibao-tiled"
        with its local-memory tile, whose trace holds the tile's global
        reads), "ibao-surfels", "normals", ...
    depth, camera, normals :
        As for :func:`ibao_cl.ibao` (kernels that reconstruct normals ignore
        given ones).
    ao : (H, W) array_like, optional
        The image the bilateral filter reads (default: the raw SSAO of the view).
    local_size : (int, int)
        Work-group size of the modelled GPU dispatch, in work-items (pixels).
    params : optional
        The kernel's already checked parameters (its host module's
        ``*Params``), instead of ``method_params``.
    record_loads : bool
        Also return the load record of an ``IBAO_RECORD_LOADS`` build
        (:attr:`TracedRun.loads`); a work-item with more loads than trace
        slots shows one load at fetch ``stride``.
    method_params :
        The kernel's parameters (``radius``, ``samples``, ...), as the public
        functions take them.
    """
    spec = methods.kernel(kernel)
    height, width = (tuple(np.shape(depth)) + (0, 0))[:2]
    if width > MAX_TRACED_WIDTH or height > MAX_TRACED_HEIGHT:
        raise InputError(f"depth is {width}x{height}; a traced image is at most {MAX_TRACED_WIDTH}x"
                         f"{MAX_TRACED_HEIGHT} pixels (the trace word's 15 column and 13 row bits, kernels/common.h)")
    normals = None if spec.reconstructs_normals else normals
    frame = upload_frame(depth, camera, normals, device=device, lanes=1, local_size=tuple(local_size), tag="trace")
    rt = frame.runtime
    params = spec.check(method_params) if params is None else params
    state, ready = spec.prepare(frame, params, ao)
    out = rt.buffer("trace:out", frame.shape.padded_pixels * 8)
    stride = spec.stride(frame, params)
    (global_x, global_y), local = frame.shape.ndrange(1)
    items = global_x * global_y
    slots = np.full(items * (stride + (stride + 1 if record_loads else 0)), UNUSED, dtype=np.uint32)
    trace_buf, copied = rt.upload(f"trace:slots:{stride}:{int(record_loads)}", slots)
    done = spec.enqueue(frame, params, state, out, TraceBuffer(trace_buf, record_loads), [copied, *ready])
    output = rt.download_image(out, frame.shape, spec.output(params), wait_for=[done])
    raw = rt.download(trace_buf, slots.shape, np.uint32, wait_for=[done])
    loads = decode_trace(raw[items * stride:], stride + 1) if record_loads else None
    return TracedRun(decode_trace(raw[: items * stride], stride), output, (global_x, global_y), local,
                     spec.texels(params), loads)

