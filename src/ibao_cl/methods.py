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

from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from .bilateral import Filtered, bilateral_trace_stride, enqueue_bilateral, method_filter
from . import _checks
from .errors import InputError, InputTypeError
from .frame import RECONSTRUCT_TRACE_STRIDE, DeviceFrame, enqueue_normals
from .gtao import GTAOParams, enqueue_gtao, enqueue_gtao_method, gtao, gtao_trace_stride
from .hbao import HBAOParams, enqueue_hbao, enqueue_hbao_method, hbao, hbao_trace_stride
from .ssrt import SSRTParams, enqueue_ssrt, enqueue_ssrt_method, ssrt, ssrt_trace_stride
from .ibao import (DEINTERLEAVE_AXES, DEINTERLEAVE_TRACE_STRIDE, MAX_MIP_LEVELS, MIP_TRACE_STRIDE,
                   SURFELS_TRACE_STRIDE, IBAOParams, chain_layout, enqueue_deinterleave_pass, enqueue_ibao,
                   enqueue_ibao_method, enqueue_surfel_mip, enqueue_surfels, ibao, ibao_trace_stride, mip_shapes,
                   surfel_buffer)
from .pipeline import Enqueue, keywords_of
from .ssao import SSAOParams, enqueue_ssao, enqueue_ssao_method, ssao, ssao_trace_stride
from .vbao import VBAOParams, enqueue_vbao, enqueue_vbao_method, vbao, vbao_trace_stride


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
    #: bytes per texel of buffers 0 (depth), 1 (normals), 2 (AO) as read, then of IBAO's mip levels 1.. if it reads
    #: them; or a function of the checked parameters giving them (IBAO's surfel format)
    texel_bytes: tuple[int, ...] | Callable[[Any], tuple[int, ...]]
    check: Callable[[dict], Any]
    stride: Callable[[DeviceFrame, Any], int]
    enqueue: Callable[..., Any]
    output_dtype: np.dtype | Callable[[Any], np.dtype] = np.dtype(np.float32)  #: or a function of the parameters
    prepare: Callable[..., tuple] = lambda frame, params, ao: (None, [])
    lanes: int | None = None  #: pixels per work-item it must run with (None: the device's choice)
    reconstructs_normals: bool = False  #: it ignores given normals

    def texels(self, params) -> tuple[int, ...]:
        """Bytes per texel of the buffers the pass reads with checked ``params``."""
        return self.texel_bytes(params) if callable(self.texel_bytes) else self.texel_bytes

    def output(self, params) -> np.dtype:
        """The dtype of the pass's output image with checked ``params``."""
        return self.output_dtype(params) if callable(self.output_dtype) else self.output_dtype

    def run_once(self, frame: DeviceFrame, params, *, tag: str = "kernel") -> np.ndarray:
        """The pass run once, untraced, on a resident ``frame`` with its inputs prepared: its output image."""
        rt = frame.runtime
        dtype = self.output(params)
        out = rt.buffer(f"{tag}:out", frame.shape.padded_pixels * dtype.itemsize)
        state, ready = self.prepare(frame, params, None)
        done = self.enqueue(frame, params, state, out, None, ready)
        return rt.download_image(out, frame.shape, dtype=dtype, wait_for=[done])


@dataclass(frozen=True)
class Method:
    """One way of computing AO, as every command and the bench run it.

    ``function(depth, camera, normals=, **keywords)`` is the public function;
    ``check(keywords)`` makes its checked parameters (the function's own
    checks) and ``enqueue(frame, params, out)`` enqueues its passes -- the
    very function the public function runs (:mod:`ibao_cl.pipeline`), so the
    bench times what a user's call runs.  ``keywords`` are those ``check``
    takes, read off the parameters classes.
    """

    name: str
    label: str
    function: Callable[..., np.ndarray]
    kernels: tuple[str, ...]
    main: str
    check: Callable[[dict], Any]
    enqueue: Enqueue
    keywords: tuple[str, ...]
    fixed: dict = field(default_factory=dict)  #: keywords the method fixes (``ssao-raw``: blur=False)
    #: Division + square-root pairs per sample in the main kernel's loop, counted in its source (a
    #: division and a square root count half a pair each): the arithmetic that bounds it on CPUs,
    #: which the bench compares with the device's div+sqrt ceiling.
    div_sqrt_per_sample: float = 1.0
    #: ``passes(params)``: the kernels of the registry that a call with checked ``params`` runs, one per event
    #: of ``enqueue``, in order, each with the keywords that pick its launch (IBAO's ``mip_level``); None:
    #: one pass per kernel of ``kernels``.
    passes: Callable[[Any], list] | None = None
    #: A reference method (``ssrt``, the ray-march limit): slow and exact about what it assumes; it runs at its
    #: own rays and steps whatever sample count a comparison is at (``samples`` is dropped), and the bench's
    #: timed sweep and the profiler's defaults leave it out.
    reference: bool = False

    def passes_of(self, keywords: dict) -> list[tuple[str, dict]]:
        """``(kernel, extra keywords)`` of every pass a call with ``keywords`` runs, in order."""
        if self.passes is None:
            return [(k, {}) for k in self.kernels]
        return self.passes(self.params(keywords))

    def _own(self, keywords: dict) -> dict:
        """``keywords`` without ``samples`` for a reference method (it runs at its own rays and steps)."""
        return {k: v for k, v in keywords.items() if k != "samples"} if self.reference else keywords

    def params(self, keywords: dict):
        """The checked parameters of ``keywords`` (the method's fixed ones may not be given)."""
        keywords = self._own(keywords)
        fixed = set(keywords) & set(self.fixed)
        if fixed:
            raise InputTypeError(f"method {self.name!r} fixes {', '.join(f'{k}={self.fixed[k]!r}' for k in fixed)}")
        unknown = sorted(set(keywords) - set(self.keywords))
        if unknown:
            raise InputTypeError(f"method {self.name!r}: unexpected parameters {unknown}; it takes "
                                 f"{', '.join(self.keywords)}")
        return self.check({**keywords, **self.fixed})

    def pipeline(self, frame: DeviceFrame, keywords: dict, out) -> Callable[[], list]:
        """A function that enqueues the method's passes on resident ``frame`` into ``out`` (their events)."""
        params = self.params(keywords)
        return lambda: self.enqueue(frame, params, out)

    def run(self, depth, camera, normals=None, **keywords) -> np.ndarray:
        """The AO of one depth map: the public function with this method's fixed keywords."""
        keywords = self._own(keywords)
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

#: The filter's keywords as the filtered methods take them (``blur``, ``blur_radius``, ``depth_tolerance``),
#: and as its kernel takes them (also ``sigma`` and ``normal_power``).
FILTER_KEYWORDS = keywords_of(Filtered.check)
FILTER_KERNEL_KEYWORDS = keywords_of(method_filter)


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
    "bilateral", (4, 4, 4), lambda keywords: method_filter(**pick(keywords, FILTER_KERNEL_KEYWORDS)),
    bilateral_trace_stride,
    lambda frame, p, state, out, trace, wait_for: enqueue_bilateral(frame, p, state, out, trace=trace,
                                                                    wait_for=wait_for),
    prepare=_bilateral_input,
)


def register_filtered(name: str, label: str, function: Callable[..., np.ndarray], params_class,
                      enqueue_method: Enqueue, enqueue_pass: Callable[..., Any], trace_stride: Callable, *,
                      div_sqrt_per_sample: float) -> None:
    """Register ``name`` (the pass then the bilateral filter), ``name-raw`` (the pass alone) and kernel ``name-raw``.

    ``function`` is the public function (with ``blur=``); its parameters are
    :class:`~ibao_cl.bilateral.Filtered` of ``params_class`` and its passes
    ``enqueue_method``; ``enqueue_pass(frame, params, out, trace=, wait_for=)``
    enqueues the sampling pass alone (the profiler's kernel).
    """
    raw_name = f"{name}-raw"
    pass_keywords = keywords_of(params_class.check)

    def check(keywords: dict) -> Filtered:
        sampling = params_class.check(**{k: v for k, v in keywords.items() if k in pass_keywords})
        return Filtered.check(sampling, **{k: v for k, v in keywords.items() if k in FILTER_KEYWORDS})

    def check_pass(keywords: dict):
        return params_class.check(**pick(keywords, pass_keywords, ignored=FILTER_KERNEL_KEYWORDS))

    every = pass_keywords + FILTER_KEYWORDS
    def passes(params: Filtered) -> list:
        return [(raw_name, {})] + ([("bilateral", {})] if params.blur is not None else [])

    register(
        Method(raw_name, f"{label} raw", function, (raw_name,), raw_name, check, enqueue_method,
               tuple(k for k in every if k != "blur"), fixed={"blur": False},
               div_sqrt_per_sample=div_sqrt_per_sample, passes=passes),
        Kernel(raw_name, (4, 4, 4), check_pass, trace_stride,
               lambda frame, p, state, out, trace, wait_for: enqueue_pass(frame, p, out, trace=trace,
                                                                          wait_for=wait_for)),
    )
    register(Method(name, f"{label} + bilateral", function, (raw_name, "bilateral"), raw_name, check,
                    enqueue_method, every, div_sqrt_per_sample=div_sqrt_per_sample, passes=passes))


# SSAO (paper section IV), the paper's traditional baseline.
register_filtered("ssao", "SSAO", ssao, SSAOParams, enqueue_ssao_method, enqueue_ssao, ssao_trace_stride,
                  div_sqrt_per_sample=1.0)

# HBAO (Bavoil, Sainz & Dimitrov 2008): horizons marched along rotated screen directions.
register_filtered("hbao", "HBAO", hbao, HBAOParams, enqueue_hbao_method, enqueue_hbao, hbao_trace_stride,
                  div_sqrt_per_sample=1.5)

# GTAO (Jimenez et al. 2016, with XeGTAO's practical choices): horizons per view-space slice, integrated
# in closed form against the projected normal.
register_filtered("gtao", "GTAO", gtao, GTAOParams, enqueue_gtao_method, enqueue_gtao, gtao_trace_stride,
                  div_sqrt_per_sample=1.3)

# VBAO (Therrien, Levesque & Gilet 2023): GTAO's slices with a visibility bitmask of sectors, so that light
# passes behind objects thinner than `thickness`.
register_filtered("vbao", "VBAO", vbao, VBAOParams, enqueue_vbao_method, enqueue_vbao, vbao_trace_stride,
                  div_sqrt_per_sample=4.2)


# --- IBAO (paper section V) -------------------------------------------------------------------------------

IBAO_KEYWORDS = keywords_of(IBAOParams.check)


def _ibao_params(keywords: dict) -> IBAOParams:
    return IBAOParams.check(**pick(keywords, IBAO_KEYWORDS, ignored=()))


def _ibao_of(params) -> IBAOParams:
    """The IBAO parameters of a surfel pass's checked parameters (a mip pass carries its level beside them)."""
    return params.params if isinstance(params, MipPass) else params


def _surfel_texel_bytes(params) -> tuple[int, ...]:
    """IBAO's surfel passes read surfels at level 0 (buffer 0) and at every mip level."""
    texel = _ibao_of(params).surfel_bytes
    return (texel, 4, 4) + (texel,) * MAX_MIP_LEVELS


def _surfel_dtype(params) -> np.dtype:
    """A surfel texel as the surfel passes write it (IBAOParams.surfel_dtype)."""
    return _ibao_of(params).surfel_dtype


def _surfels_ready(frame: DeviceFrame, params, ao):
    surfels = surfel_buffer(frame, params, "kernel:ibao:surfels")
    return surfels, [enqueue_surfels(frame, params, surfels)]


@dataclass(frozen=True)
class MipPass:
    """One pass of the surfel mip chain: level ``level`` of the chain of ``params``."""

    params: IBAOParams
    level: int


def _ibao_mip_params(keywords: dict) -> MipPass:
    """IBAO's keywords and ``mip_level`` (default 1): the level the pass builds."""
    keywords = dict(keywords)
    level = keywords.pop("mip_level", 1)
    params = _ibao_params(keywords)
    if not params.mip_levels:
        raise InputError("kernel 'ibao-mip' builds the surfel mip chain: it needs mip_levels >= 1")
    level = _checks.integer("mip_level", level, 1, params.mip_levels)
    return MipPass(params, level)


def _levels_below_ready(frame: DeviceFrame, p: MipPass, ao):
    """The chain buffer with the levels below ``p.level`` filled: the pass's input."""
    surfels = surfel_buffer(frame, p.params, "kernel:ibao-mip:surfels")
    return surfels, [enqueue_surfels(frame, p.params, surfels, up_to=p.level - 1)]


def _ibao_passes(params: IBAOParams) -> list:
    levels = [("ibao-mip", {"mip_level": m}) for m in range(1, params.mip_levels + 1)]
    deinterleave = [(f"ibao-deinterleave-{axis}", {}) for axis in DEINTERLEAVE_AXES] if params.filtered else []
    return [("ibao-surfels", {}), *levels, ("ibao", {}), *deinterleave]


def _mip_level(frame: DeviceFrame, p: MipPass, chain, out, trace, wait_for):
    """Level ``p.level`` of the surfel chain from the level below, copied into the top-left ``ceil(H/2^m) x
    ceil(W/2^m)`` of ``out`` (the rest of ``out`` zeros)."""
    built = enqueue_surfel_mip(frame, p.params, chain, p.level, trace=trace, wait_for=wait_for)
    level = mip_shapes(frame.shape, p.level)[p.level]
    rt = frame.runtime
    cleared = rt.fill_zeros(out, wait_for=[built])
    texel = p.params.surfel_bytes
    base, pitch = chain_layout(frame.shape, p.params.mip_levels).level(p.level)
    return rt.copy_rows(chain, out, rows=level.height, row_bytes=level.width * texel, src_offset=base * texel,
                        src_pitch=pitch * texel, dst_pitch=frame.shape.pitch * texel, wait_for=[cleared])


def _ibao_kernel(tile: bool) -> Kernel:
    return Kernel(
        "ibao-tiled" if tile else "ibao", _surfel_texel_bytes, _ibao_params,
        lambda frame, p: ibao_trace_stride(frame, p, tile),
        lambda frame, p, surfels, out, trace, wait_for: enqueue_ibao(
            frame, p, out, surfels=surfels, tile=tile, trace=trace, deinterleave=False, wait_for=wait_for),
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
           ("ibao-surfels", "ibao-mip", "ibao", *(f"ibao-deinterleave-{axis}" for axis in DEINTERLEAVE_AXES)),
           "ibao", _ibao_params, enqueue_ibao_method, IBAO_KEYWORDS, div_sqrt_per_sample=1.0, passes=_ibao_passes),
    Kernel("ibao-surfels", (4, 4, 4), _ibao_params, lambda frame, p: SURFELS_TRACE_STRIDE,
           lambda frame, p, state, out, trace, wait_for: enqueue_surfels(  # level 0 alone: out holds one level
               frame, replace(p, mip_levels=0), out, trace=trace, wait_for=wait_for),
           output_dtype=_surfel_dtype),
    # One level of the surfel mip chain (``mip_level``, default 1: from level 0, three quarters of the chain's work).
    Kernel("ibao-mip", _surfel_texel_bytes, _ibao_mip_params, lambda frame, p: MIP_TRACE_STRIDE, _mip_level,
           prepare=_levels_below_ready, output_dtype=_surfel_dtype),
    _ibao_kernel(False),
    _ibao_kernel(True),
    *(_deinterleave_kernel(axis) for axis in DEINTERLEAVE_AXES),
)

# The ray-march limit (a reference method): cosine-weighted rays marched through the depth buffer.
SSRT_KEYWORDS = keywords_of(SSRTParams.check)
register(
    Method("ssrt", "SSRT (ray-march limit)", ssrt, ("ssrt",), "ssrt",
           lambda keywords: SSRTParams.check(**pick(keywords, SSRT_KEYWORDS, ignored=())),
           enqueue_ssrt_method, SSRT_KEYWORDS, div_sqrt_per_sample=1.0, reference=True),
    Kernel("ssrt", (4, 4, 4), lambda keywords: SSRTParams.check(**pick(keywords, SSRT_KEYWORDS)),
           ssrt_trace_stride,
           lambda frame, p, state, out, trace, wait_for: enqueue_ssrt(frame, p, out, trace=trace,
                                                                      wait_for=wait_for)),
)

# The normal reconstruction every method's frame runs when no normals are given.
KERNELS["normals"] = Kernel(
    "normals", (4, 4, 4), lambda keywords: None, lambda frame, p: RECONSTRUCT_TRACE_STRIDE,
    lambda frame, p, state, out, trace, wait_for: enqueue_normals(frame, None, trace=trace, out=out,
                                                                  wait_for=wait_for),
    output_dtype=np.dtype(np.uint32), reconstructs_normals=True,
)
