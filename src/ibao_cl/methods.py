"""The registry: every AO method and every kernel it launches, declared once.

The command line, the quality figures, the profiler and the bench read this
module; none of them names a method.  Adding a method is one host module,
one kernel file, one :func:`register` call here (its :class:`Method` and its
:class:`Kernel` passes) and its twin and tests.

One vocabulary everywhere (commands, files, JSON):

- a **method** is what a user runs: ``ssao`` (SSAO then the bilateral
  filter, the paper's full traditional pipeline), ``ssao-raw`` (the SSAO pass
  alone), ``ibao`` (the surfel prepass then IBAO);
- a **kernel** is one pass on the device, what the profiler traces:
  ``ssao-raw``, ``bilateral``, ``ibao-surfels``, ``ibao``, ``ibao-tiled``,
  ``ibao-deinterleave-rows``, ``ibao-deinterleave-columns``, ``normals``.  A
  method's ``kernels`` are the passes it enqueues, in order; its ``main``
  kernel is the one that samples the neighbourhood.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .bilateral import BilateralParams, bilateral_trace_stride, enqueue_bilateral, enqueue_filtered
from .ibao import (DEINTERLEAVE_AXES, DEINTERLEAVE_TRACE_STRIDE, SURFELS_TRACE_STRIDE, IBAOParams,
                   enqueue_deinterleave_pass, enqueue_ibao, enqueue_surfels, ibao, ibao_trace_stride)
from .ssao import SSAOParams, enqueue_ssao, ssao, ssao_trace_stride
from .vbao import VBAOParams, enqueue_vbao, vbao, vbao_trace_stride
from .errors import InputError, InputTypeError
from .frame import RECONSTRUCT_TRACE_STRIDE, DeviceFrame, enqueue_normals
from .gtao import GTAOParams, enqueue_gtao, gtao, gtao_trace_stride
from .hbao import HBAOParams, enqueue_hbao, hbao, hbao_trace_stride


@dataclass(frozen=True)
class Kernel:
    """One device pass as the profiler traces and times it.

    ``check(keywords)`` turns the public function's keywords into the pass's
    checked parameters; ``prepare(frame, params, ao)`` enqueues what the pass
    reads besides depth and normals (IBAO's surfels, the filter's input) and
    returns ``(state, events)``; ``enqueue(frame, params, state, out, trace,
    wait_for)`` enqueues the pass itself into ``out`` and returns its event;
    ``stride(frame, params)`` is the most fetches one work-item may trace.
    """

    name: str
    texel_bytes: tuple[int, int, int]  #: bytes per texel of buffers 0 (depth), 1 (normals), 2 (AO) as read
    check: Callable[[dict], Any]
    stride: Callable[[DeviceFrame, Any], int]
    enqueue: Callable[..., Any]
    output_dtype: np.dtype = np.dtype(np.float32)
    prepare: Callable[..., tuple] = lambda frame, params, ao: (None, [])
    lanes: int | None = None  #: pixels per work-item it must run with (None: the device's choice)
    reconstructs_normals: bool = False  #: it ignores given normals


@dataclass(frozen=True)
class Method:
    """One way of computing AO, as every command and the bench run it.

    ``run(depth, camera, normals, **keywords)`` is the public function;
    ``pipeline(frame, keywords, out)`` returns a function that enqueues the
    method's passes on a resident frame into ``out`` and returns their events
    in order -- exactly the passes the public function enqueues, so that the
    bench times what a user's call runs.
    """

    name: str
    label: str
    function: Callable[..., np.ndarray]
    kernels: tuple[str, ...]
    main: str
    pipeline: Callable[..., Callable[[], list]]
    fixed: dict = field(default_factory=dict)  #: keywords the method fixes (``ssao-raw``: blur=False)
    #: Division + square-root pairs per sample in the main kernel's loop, counted in its source (a
    #: division and a square root count half a pair each): the arithmetic that bounds it on CPUs,
    #: which the bench compares with the device's div+sqrt ceiling.
    div_sqrt_per_sample: float = 1.0

    def run(self, depth, camera, normals=None, **keywords) -> np.ndarray:
        """The AO of one depth map: the public function with this method's fixed keywords."""
        return self.function(depth, camera, normals=normals, **keywords, **self.fixed)


METHODS: dict[str, Method] = {}
KERNELS: dict[str, Kernel] = {}


def register(method: Method, *kernels: Kernel) -> None:
    """Add a method and the kernels it introduces to the registry."""
    for k in kernels:
        KERNELS[k.name] = k
    missing = [k for k in method.kernels if k not in KERNELS]
    if missing:
        raise ValueError(f"method {method.name!r} uses unregistered kernels {missing}")
    METHODS[method.name] = method


def method(name: str) -> Method:
    """The registered :class:`Method` called ``name``."""
    if not isinstance(name, str):
        raise InputTypeError(f"method must be a name (str), got {type(name).__name__}")
    if name not in METHODS:
        raise InputError(f"unknown method {name!r}; choose from {', '.join(METHODS)}")
    return METHODS[name]



def kernel(name: str) -> Kernel:
    """The registered :class:`Kernel` called ``name`` (a method name is refused with its kernels listed)."""
    if name in KERNELS:
        return KERNELS[name]
    if name in METHODS:
        raise InputError(f"{name!r} is a method of kernels {', '.join(METHODS[name].kernels)}: "
                         f"trace one of them")
    raise InputError(f"unknown kernel {name!r}; choose from {', '.join(KERNELS)}")


def pick(keywords: dict, names: tuple[str, ...], *, ignored: tuple[str, ...] = ("radius", "samples")) -> dict:
    """The keywords of ``names`` present in ``keywords``; others (except ``ignored``) are an error."""
    unknown = set(keywords) - set(names) - set(ignored)
    if unknown:
        raise InputTypeError(f"unexpected parameters {sorted(unknown)}; this takes {', '.join(names)}")
    return {k: keywords[k] for k in names if k in keywords}


# --- Filtered methods: a noisy sampling pass, then the bilateral filter (paper Fig. 3) ------------------

#: The filter's keywords as the filtered methods' public functions name them (its window is ``blur_radius``).
BLUR_KEYS = {"blur_radius": "radius", "sigma": "sigma", "depth_tolerance": "depth_tolerance",
             "normal_power": "normal_power"}


def _blur_params(keywords: dict, ignored: tuple[str, ...] = ()) -> BilateralParams:
    picked = pick(keywords, tuple(BLUR_KEYS), ignored=ignored)
    return BilateralParams.check(**{BLUR_KEYS[k]: v for k, v in picked.items()})


def _filter_input(tag: str, ao, frame: DeviceFrame, default: Callable[[Any], list]):
    """A filter's input image and its events: ``ao`` uploaded, or what ``default(buffer)`` enqueues into it."""
    from ._checks import accessibility_image, check_same_shape

    rt = frame.runtime
    if ao is None:
        raw = rt.buffer(f"kernel:{tag}:in", frame.shape.padded_pixels * 4)
        return raw, default(raw)
    ao = accessibility_image(ao, "ao")
    check_same_shape("ao", ao, "depth", (frame.shape.height, frame.shape.width))
    raw, copied = rt.upload_image(f"kernel:{tag}:in", ao, frame.shape)
    return raw, [copied]


def _bilateral_input(frame: DeviceFrame, params, ao):
    """The filter's input: ``ao`` uploaded, or by default the view's raw SSAO."""
    return _filter_input("bilateral", ao, frame, lambda raw: [enqueue_ssao(frame, SSAOParams.check(), raw)])


KERNELS["bilateral"] = Kernel(
    "bilateral", (4, 4, 4), lambda keywords: _blur_params(keywords, ignored=("radius", "samples")),
    bilateral_trace_stride,
    lambda frame, p, state, out, trace, wait_for: enqueue_bilateral(frame, p, state, out, trace=trace,
                                                                    wait_for=wait_for),
    prepare=_bilateral_input,
)


def register_filtered(name: str, label: str, function: Callable[..., np.ndarray], params_class, keys: tuple,
                      enqueue_pass: Callable[..., Any], trace_stride: Callable, *, div_sqrt_per_sample: float) -> None:
    """Register ``name`` (the pass then the bilateral filter), ``name-raw`` (the pass alone) and kernel ``name-raw``.

    ``function`` is the public function (with ``blur=``), ``params_class.check``
    takes ``keys``, and ``enqueue_pass(frame, params, out, trace=, wait_for=)``
    enqueues the sampling pass.
    """
    raw_name = f"{name}-raw"

    def check(keywords: dict):
        return params_class.check(**pick(keywords, keys, ignored=tuple(BLUR_KEYS)))

    def pipeline(blur: bool):
        def build(frame: DeviceFrame, keywords: dict, out) -> Callable[[], list]:
            params = check(keywords)
            if not blur:
                return lambda: [enqueue_pass(frame, params, out)]
            blur_params = _blur_params(keywords, ignored=keys)
            return lambda: enqueue_filtered(enqueue_pass, frame, params, blur_params, out,
                                            tag=f"pipeline:{raw_name}")
        return build

    register(
        Method(raw_name, f"{label} raw", function, (raw_name,), raw_name, pipeline(False), fixed={"blur": False},
               div_sqrt_per_sample=div_sqrt_per_sample),
        Kernel(raw_name, (4, 4, 4), check, trace_stride,
               lambda frame, p, state, out, trace, wait_for: enqueue_pass(frame, p, out, trace=trace,
                                                                          wait_for=wait_for)),
    )
    register(Method(name, f"{label} + bilateral", function, (raw_name, "bilateral"), raw_name, pipeline(True),
                    div_sqrt_per_sample=div_sqrt_per_sample))


# SSAO (paper section IV), the paper's traditional baseline.
register_filtered("ssao", "SSAO", ssao, SSAOParams,
                  ("radius", "samples", "bias", "intensity", "tile", "seed", "power"), enqueue_ssao, ssao_trace_stride, div_sqrt_per_sample=1.0)

# HBAO (Bavoil, Sainz & Dimitrov 2008): horizons marched along rotated screen directions.
register_filtered("hbao", "HBAO", hbao, HBAOParams,
                  ("radius", "samples", "directions", "bias", "falloff", "strength", "tile", "seed", "power"),
                  enqueue_hbao, hbao_trace_stride, div_sqrt_per_sample=1.5)

# GTAO (Jimenez et al. 2016, with XeGTAO's practical choices): horizons per view-space slice, integrated
# in closed form against the projected normal.
register_filtered("gtao", "GTAO", gtao, GTAOParams,
                  ("radius", "samples", "steps", "falloff", "thin_occluders", "power", "tile"),
                  enqueue_gtao, gtao_trace_stride, div_sqrt_per_sample=1.3)

# VBAO (Therrien, Levesque & Gilet 2023): GTAO's slices with a visibility bitmask of sectors, so that light
# passes behind objects thinner than `thickness`.
register_filtered("vbao", "VBAO", vbao, VBAOParams,
                  ("radius", "samples", "thickness", "steps", "falloff", "power", "tile"),
                  enqueue_vbao, vbao_trace_stride, div_sqrt_per_sample=4.2)


# --- IBAO (paper section V) -------------------------------------------------------------------------------

IBAO_KEYS = ("radius", "samples", "max_radius_px", "bias", "strength", "emitter", "combine", "form_factor", "pattern",
             "power")


def _ibao_params(keywords: dict) -> IBAOParams:
    return IBAOParams.check(**pick(keywords, IBAO_KEYS, ignored=()))


def _ibao_pipeline(frame: DeviceFrame, keywords: dict, out) -> Callable[[], list]:
    params = _ibao_params(keywords)
    surfels = frame.runtime.buffer("pipeline:ibao:surfels", frame.shape.padded_pixels * 8)

    def enqueue() -> list:
        events = [enqueue_surfels(frame, params, surfels)]
        enqueue_ibao(frame, params, out, surfels=surfels, wait_for=events[:1], events=events)
        return events

    return enqueue


def _surfels_ready(frame: DeviceFrame, params, ao):
    surfels = frame.runtime.buffer("kernel:ibao:surfels", frame.shape.padded_pixels * 8)
    return surfels, [enqueue_surfels(frame, params, surfels)]


def _ibao_kernel(tile: bool) -> Kernel:
    return Kernel(
        "ibao-tiled" if tile else "ibao", (8, 4, 4), _ibao_params,
        lambda frame, p: ibao_trace_stride(frame, p, tile),
        lambda frame, p, surfels, out, trace, wait_for: enqueue_ibao(
            frame, p, out, surfels=surfels, tile=tile, trace=trace, wait_for=wait_for),
        prepare=_surfels_ready, lanes=1 if tile else None,
    )


def _deinterleave_input(axis: str):
    """The input of de-interleaving pass ``axis``: ``ao`` uploaded, or by default what the passes before it
    make of the view (IBAO's sampling pass, then for the columns the rows pass)."""
    def prepare(frame: DeviceFrame, params, ao):
        def default(raw) -> list:
            if axis == "rows":
                return [enqueue_ibao(frame, params, raw, deinterleave=False)]
            sampled_buf = frame.runtime.buffer("kernel:ibao-deinterleave:sampled", frame.shape.padded_pixels * 4)
            sampled = enqueue_ibao(frame, params, sampled_buf, deinterleave=False)
            return [enqueue_deinterleave_pass(frame, params, "rows", sampled_buf, raw, wait_for=[sampled])]
        return _filter_input(f"ibao-deinterleave-{axis}", ao, frame, default)
    return prepare


def _deinterleave_kernel(axis: str) -> Kernel:
    return Kernel(
        f"ibao-deinterleave-{axis}", (4, 4, 4), _ibao_params, lambda frame, p: DEINTERLEAVE_TRACE_STRIDE,
        lambda frame, p, ao_in, out, trace, wait_for: enqueue_deinterleave_pass(
            frame, p, axis, ao_in, out, trace=trace, wait_for=wait_for),
        prepare=_deinterleave_input(axis),
    )


# With the interleaved pattern (the default) ibao() runs the two de-interleaving passes after the sampling pass.
register(
    Method("ibao", "IBAO", ibao,
           ("ibao-surfels", "ibao", *(f"ibao-deinterleave-{axis}" for axis in DEINTERLEAVE_AXES)), "ibao",
           _ibao_pipeline, div_sqrt_per_sample=1.0),
    Kernel("ibao-surfels", (4, 4, 4), _ibao_params, lambda frame, p: SURFELS_TRACE_STRIDE,
           lambda frame, p, state, out, trace, wait_for: enqueue_surfels(frame, p, out, trace=trace,
                                                                                wait_for=wait_for),
           output_dtype=np.dtype([("depth", "<f4"), ("area", "<f4")])),
    _ibao_kernel(False),
    _ibao_kernel(True),
    *(_deinterleave_kernel(axis) for axis in DEINTERLEAVE_AXES),
)

# The normal reconstruction every method's frame runs when no normals are given.
KERNELS["normals"] = Kernel(
    "normals", (4, 4, 4), lambda keywords: None, lambda frame, p: RECONSTRUCT_TRACE_STRIDE,
    lambda frame, p, state, out, trace, wait_for: enqueue_normals(frame, None, trace=trace, out=out,
                                                                  wait_for=wait_for),
    output_dtype=np.dtype(np.uint32), reconstructs_normals=True,
)
