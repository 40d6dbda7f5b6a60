"""Depth-aware bilateral filter of a noisy AO image (paper Fig. 3) -- host side of ``kernels/bilateral.cl``."""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np

from . import _checks
from .camera import Camera
from .frame import DeviceFrame, upload_frame

MAX_RADIUS = 8
#: Defaults of the filter: a 5 x 5 window (covering the 4 x 4 noise tiles), zero weight at a 10 % depth step,
#: and with normals the normal term ``max(0, n_p . n_q) ** 8``.
RADIUS = 2
DEPTH_TOLERANCE = 0.1
NORMAL_POWER = 8
#: The filtered methods (SSAO, HBAO, GTAO, VBAO + bilateral) filter by depth alone.
METHOD_NORMAL_POWER = 0


@functools.lru_cache(maxsize=None)
def spatial_weights(radius: int, sigma: float) -> np.ndarray:
    """Gaussian weights ``exp(-(dx^2 + dy^2) / (2 sigma^2))`` of the ``(2r+1)^2`` window, float32."""
    offsets = np.arange(-radius, radius + 1, dtype=np.float64)
    dist2 = offsets[None, :] ** 2 + offsets[:, None] ** 2
    weights = np.exp(-dist2 / (2.0 * sigma * sigma)).astype(np.float32)
    weights.setflags(write=False)
    return weights


@dataclass(frozen=True)
class BilateralParams:
    """Checked parameters of one bilateral pass (see :func:`bilateral`)."""

    blur_radius: int  #: half-width of the window, pixels (``radius`` is the AO radius everywhere else)
    sigma: float
    depth_tolerance: float
    normal_power: int

    @classmethod
    def check(cls, *, blur_radius=RADIUS, sigma=None, depth_tolerance=DEPTH_TOLERANCE,
              normal_power=NORMAL_POWER) -> BilateralParams:
        blur_radius = _checks.integer("blur_radius", blur_radius, 1, MAX_RADIUS)
        return cls(
            blur_radius=blur_radius,
            sigma=float(blur_radius) if sigma is None else _checks.bounded("sigma", sigma, _checks.SIGMA_RANGE,
                                                                      unit="pixels"),
            depth_tolerance=_checks.bounded("depth_tolerance", depth_tolerance, _checks.TOLERANCE_RANGE,
                                            unit="(relative depth step)"),
            normal_power=_checks.integer("normal_power", normal_power, 0, 64),
        )


def bilateral_trace_stride(frame: DeviceFrame, params: BilateralParams) -> int:
    """Trace slots per work-item of the filter: its own depth (and normal), then depth, AO (and normal) per neighbour."""
    own, reads = (2, 3) if params.normal_power > 0 else (1, 2)
    return own + reads * (2 * params.blur_radius + 1) ** 2


def enqueue_bilateral(frame: DeviceFrame, params: BilateralParams, ao_in, out, *, trace=None, wait_for=None):
    """Enqueue the filter of device image ``ao_in`` into ``out`` (both pitched like ``frame``)."""
    weights = frame.runtime.constant("bilateral:spatial", spatial_weights(params.blur_radius, params.sigma))
    return frame.launch(
        "bilateral", "bilateral.cl", "bilateral",
        ao_in, frame.depth, frame.normals, out, weights, *frame.image_args(), np.float32(params.depth_tolerance),
        defines={"RADIUS": params.blur_radius, "NORMAL_POWER": params.normal_power}, trace=trace,
        trace_stride=bilateral_trace_stride(frame, params), wait_for=wait_for,
    )


def method_filter(*, blur_radius=RADIUS, depth_tolerance=DEPTH_TOLERANCE, sigma=None,
                  normal_power=METHOD_NORMAL_POWER) -> BilateralParams:
    """The filter as the filtered methods run it, in their keywords (``blur_radius`` is its window)."""
    blur_radius = _checks.integer("blur_radius", blur_radius, 1, MAX_RADIUS)
    return BilateralParams.check(blur_radius=blur_radius, sigma=sigma, depth_tolerance=depth_tolerance,
                                 normal_power=normal_power)


@dataclass(frozen=True)
class Filtered:
    """A filtered method's parameters: its sampling pass's, and the filter's that follows it.

    ``blur`` is None for the raw pass alone (``blur=False``).
    """

    sampling: Any
    blur: BilateralParams | None

    @classmethod
    def check(cls, sampling, *, blur=True, blur_radius=RADIUS, depth_tolerance=DEPTH_TOLERANCE) -> Filtered:
        """``sampling`` (checked pass parameters) and the filter's keywords, checked whether or not ``blur``."""
        blur = _checks.boolean("blur", blur)
        params = method_filter(blur_radius=blur_radius, depth_tolerance=depth_tolerance)
        return cls(sampling, params if blur else None)


def enqueue_filtered(enqueue_pass: Callable[..., Any], frame: DeviceFrame, params: Filtered, out, *,
                     tag: str) -> list:
    """A filtered method's passes: the sampling pass, then (unless ``params.blur`` is None) the filter.

    ``enqueue_pass(frame, params, out, wait_for=...)`` is the method's pass (SSAO, HBAO, GTAO, VBAO); with
    the filter it writes a pooled buffer named ``"<tag>:raw"``.  Returns the events in order.
    """
    if params.blur is None:
        return [enqueue_pass(frame, params.sampling, out)]
    raw = frame.runtime.buffer(f"{tag}:raw", frame.shape.padded_pixels * 4)
    sampled = enqueue_pass(frame, params.sampling, raw)
    return [sampled, enqueue_bilateral(frame, params.blur, raw, out, wait_for=[sampled])]


def filtered_method(enqueue_pass: Callable[..., Any], tag: str) -> Callable[[DeviceFrame, Filtered, Any], list]:
    """The ``enqueue_<tag>_method`` of a filtered method: :func:`enqueue_filtered` of its pass ``enqueue_pass``.

    The one definition of the filtered methods' passes (SSAO, HBAO, GTAO, VBAO); each method module names the
    result ``enqueue_<tag>_method`` (its ``__module__`` and ``__qualname__`` say so, so that it pickles by name).
    """
    def enqueue_method(frame: DeviceFrame, params: Filtered, out) -> list:
        return enqueue_filtered(enqueue_pass, frame, params, out, tag=tag)

    enqueue_method.__module__ = enqueue_pass.__module__
    enqueue_method.__name__ = enqueue_method.__qualname__ = f"enqueue_{tag}_method"
    enqueue_method.__doc__ = (f"The passes of :func:`{tag}` on a resident frame: raw {tag.upper()}, then the filter "
                              "unless ``blur=False``.")
    return enqueue_method


def bilateral(
    ao: np.ndarray,
    depth: np.ndarray,
    *,
    blur_radius: int = RADIUS,
    sigma: float | None = None,
    depth_tolerance: float = DEPTH_TOLERANCE,
    normals: np.ndarray | None = None,
    normal_power: int = NORMAL_POWER,
    device=None,
) -> np.ndarray:
    """Edge-preserving blur of a noisy AO image guided by depth (paper section IV, Fig. 3).

    Each output pixel is the weighted mean of its ``(2 blur_radius + 1)^2``
    window; a neighbour's weight is a spatial Gaussian times Tukey's biweight
    of the relative depth difference ``|d_q - d_p| / d_p``, which is exactly
    zero beyond ``depth_tolerance`` -- the filter never blurs across an edge.

    Parameters
    ----------
    ao : (H, W) array_like
        Ambient accessibility to filter (for example ``ssao(..., blur=False)``):
        finite and in [0, 1] at every pixel, those without a surface too.
    depth : (H, W) array_like
        Linear view depth in world units, float, surfaces within [1e-4, 1e6]
        (as for :func:`ibao_cl.ibao`); pixels without a surface (inf, NaN,
        <= 0) are neither used nor changed (their output is 1).
    blur_radius : int
        Half-width of the window in pixels, 1 to 8 (2 covers SSAO's 4x4 tile);
        the methods' ``blur_radius`` (``radius`` is always the AO radius).
    sigma : float, optional
        Standard deviation of the spatial Gaussian in pixels (default
        ``blur_radius``), 1e-3 to 1e3.
    depth_tolerance : float
        Relative depth difference (unitless) at which a neighbour's weight
        reaches zero; 1e-6 to 1e6.
    normals : (H, W, 3) array_like, optional
        View-space normals; when given, weights are also multiplied by
        ``max(0, n_p . n_q) ** normal_power``.
    normal_power : int
        Exponent of the normal term, 0 to 64 (checked always, used only
        with ``normals``).
    device : str, pyopencl.Device or Runtime, optional
        OpenCL device by name substring.

    Returns
    -------
    (H, W) float32 ndarray

    References
    ----------
    C. Tomasi, R. Manduchi, "Bilateral Filtering for Gray and Color Images",
    ICCV 1998.
    """
    ao = _checks.accessibility_image(ao, "ao")
    depth = _checks.depth_image(depth)
    _checks.check_same_shape("depth", depth, "ao", ao.shape)
    params = BilateralParams.check(blur_radius=blur_radius, sigma=sigma, depth_tolerance=depth_tolerance,
                                   normal_power=normal_power)
    if normals is None:  # the normal term needs normals; without them the filter is depth-only
        params = replace(params, normal_power=0)
    height, width = depth.shape
    # The filter reads no camera rays: any camera of the right size serves for the frame.
    frame = upload_frame(depth, Camera(width, height, 1.0, 1.0, 0.0, 0.0), normals, device=device, tag="bilateral")
    rt = frame.runtime
    ao_in, copied = rt.upload_image("bilateral:in", ao, frame.shape)
    out = rt.buffer("bilateral:out", frame.shape.padded_pixels * 4)
    done = enqueue_bilateral(frame, params, ao_in, out, wait_for=[copied])
    return rt.download_image(out, frame.shape, wait_for=[done])
