"""Argument checks shared by the public functions: clear errors that name the argument.

It also holds the numeric range the kernels support, in one place.
"""

from __future__ import annotations

import numbers

import numpy as np

from .errors import InputError, InputTypeError

# ---- the supported numeric range ------------------------------------------------
# Every kernel computes in float32: largest value 3.4e38, smallest normal 1.2e-38
# (below it devices may flush to zero, and 0/0 or inf*0 turn an AO value into NaN).
# Within these bounds every intermediate term of every kernel stays finite and
# normal, with headroom; outside them the public functions raise InputError.
# "s" below is one pixel's footprint in world units: d / f for a pinhole, 1 / f
# orthographic.  AO is scale-invariant -- depth, radius and SSAO's bias multiplied
# by one power of two (orthographic: pixels_per_unit divided by it) give the same
# image bit for bit, other factors the same to float32 rounding -- so data
# outside the range can be rescaled into it (tests/test_numeric_range.py).

#: Depth of a pixel with a surface, world units.  A reconstructed normal is the
#: cross product of two neighbour differences each about s long, so its squared
#: length ~ s^4 must stay normal: s in [1e-9, 1e9] (s^4 in [1e-36, 1e36]) over
#: FOCAL_RANGE gives d in [1e-9 * 1e5, 1e9 * 1e-3] (s^4 overflows past s = 4e9,
#: flushes below s = 3e-10 on devices without denormals).  IBAO's |Q - P|^2 >= s^2,
#: its surfel areas ~ s^2 and SSAO's and the filter's terms then have ample room.
DEPTH_RANGE = (1e-4, 1e6)
#: Focal lengths fx, fy: pixels (perspective) or pixels per world unit
#: (orthographic, s = 1 / f in [1e-5, 1e3]); the pixel footprint bound above.
FOCAL_RANGE = (1e-3, 1e5)
#: |cx|, |cy| (pixels) and the image side: |u - cx| < 2^18 keeps pixel centres
#: 1/64 px apart in float32; beyond, neighbours share one position and IBAO's
#: distance between them is 0 (cx = 1e10, say).
PRINCIPAL_POINT_MAX = 1e5
IMAGE_SIDE_MAX = 65536
#: AO radius R (world units): 100x beyond the depth range on either side;
#: IBAO's fade 1 / (0.05 R) and region R fy / d stay finite.
RADIUS_RANGE = (1e-6, 1e8)
#: SSAO's constant depth bias, world units (at most the largest radius).
SSAO_BIAS_RANGE = (0.0, 1e8)
#: IBAO's bias is a cosine: its receiver term sat(2 (n . v - bias)) is 0 for
#: every bias >= 1 and 1 for every bias <= -1.5, so wider values change nothing.
IBAO_BIAS_RANGE = (-10.0, 10.0)
#: strength (IBAO) and intensity (SSAO) multiply an occlusion of at most 256
#: (the most samples): the product stays finite; beyond 1e6 any occlusion is 0 already.
GAIN_RANGE = (0.0, 1e6)
#: IBAO's region bound, pixels: its share r^2 <= 1e8 times a surfel area
#: <= 5 s^2 <= 5e18 stays finite.
MAX_RADIUS_PX_MAX = 1e4
#: The filter's relative depth tolerance: 1 / (d * tolerance), d * tolerance in
#: [1e-10, 1e12], stays finite.
TOLERANCE_RANGE = (1e-6, 1e6)
#: The filter's spatial sigma, pixels: its float64 table exp(-r^2 / (2 sigma^2))
#: has 0/0 at the centre once sigma^2 underflows; past these bounds the table is
#: the centre alone or flat over any window already.
SIGMA_RANGE = (1e-3, 1e3)

#: How to bring out-of-range world lengths into range (scale invariance).
RESCALE_HINT = (
    "AO is scale-invariant: multiply depth, radius and SSAO's bias by one factor "
    "(orthographic cameras: divide pixels_per_unit by it) to bring them into range"
)


def _numeric_array(array, name: str, *, ndim: int, channels: int | None = None) -> np.ndarray:
    """``array`` as an ndarray of real numbers with ``ndim`` dimensions (not yet converted)."""
    try:
        arr = np.asarray(array)
    except Exception as exc:  # ragged lists and the like
        raise InputTypeError(f"{name} must be a numeric array, got {type(array).__name__}: {exc}") from None
    if arr.dtype == bool or arr.dtype.kind not in "iuf":
        raise InputTypeError(f"{name} must hold real numbers (float or integer dtype), got dtype {arr.dtype}")
    if arr.ndim != ndim:
        want = "(H, W)" if ndim == 2 else f"(H, W, {channels})"
        raise InputError(f"{name} must be a {ndim}-D array {want}, got shape {arr.shape}")
    if channels is not None and arr.shape[-1] != channels:
        raise InputError(f"{name} must have shape (H, W, {channels}), got shape {arr.shape}")
    if arr.shape[0] < 1 or arr.shape[1] < 1:
        raise InputError(f"{name} must not be empty, got shape {arr.shape}")
    return arr


def as_image(array, name: str, *, ndim: int, channels: int | None = None) -> np.ndarray:
    """``array`` as a C-contiguous float32 ndarray of ``ndim`` dimensions.

    float64, integer and non-contiguous inputs are converted (a copy); boolean,
    complex, object and string data are refused.
    """
    arr = _numeric_array(array, name, ndim=ndim, channels=channels)
    return np.ascontiguousarray(arr, dtype=np.float32)


def depth_image(depth, name: str = "depth") -> np.ndarray:
    """A linear depth map as C-contiguous float32 ``(H, W)``, checked against :data:`DEPTH_RANGE`.

    Integer maps are refused (their unit is unknown), and so is any pixel
    with a surface -- finite and > 0 -- outside the range, counted after the
    conversion to float32 (a float64 depth that overflows to inf or flushes
    to 0 there is out of range too).  ``inf``, ``NaN`` and ``<= 0`` mark
    pixels without a surface and pass.
    """
    raw = _numeric_array(depth, name, ndim=2)
    if raw.dtype.kind in "iu":
        raise InputTypeError(
            f"{name} holds integers ({raw.dtype}), but it must be linear depth in world units: "
            f"convert it first, e.g. {name}.astype(np.float32) * metres_per_unit (0 stays 0: no surface)"
        )
    with np.errstate(over="ignore"):  # overflow to inf is reported below
        d = np.ascontiguousarray(raw, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        surface = (d > 0) & (d < np.inf)
        lo, hi = np.float32(DEPTH_RANGE[0]), np.float32(DEPTH_RANGE[1])
        bad = surface & ((d < lo) | (d > hi))
        if raw.dtype != np.float32:  # finite > 0 values that float32 turns into inf or 0
            bad |= ~surface & (raw > 0) & np.isfinite(raw)
    count = int(np.count_nonzero(bad))
    if count:
        values = raw[bad]
        raise InputError(
            f"{name} has {count} pixel{'s' if count > 1 else ''} with a surface outside the supported range "
            f"[{DEPTH_RANGE[0]:g}, {DEPTH_RANGE[1]:g}] world units (values {values.min():.3g} to {values.max():.3g}): "
            f"{RESCALE_HINT}; mark pixels without a surface (a far plane, FLT_MAX) with inf, NaN or 0"
        )
    return d


def accessibility_image(ao, name: str = "ao") -> np.ndarray:
    """An AO image as C-contiguous float32 ``(H, W)``: every value finite and in [0, 1]."""
    a = as_image(ao, name, ndim=2)
    with np.errstate(invalid="ignore"):
        bad = ~((a >= 0) & (a <= 1))  # NaN fails both
    count = int(np.count_nonzero(bad))
    if count:
        values = a[bad]
        finite_values = values[np.isfinite(values)]
        seen = [f"{np.count_nonzero(np.isnan(values))} NaN", f"{np.count_nonzero(np.isinf(values))} inf"]
        if finite_values.size:
            seen.append(f"finite ones from {finite_values.min():.3g} to {finite_values.max():.3g}")
        raise InputError(
            f"{name} must hold ambient accessibility, finite and in [0, 1] at every pixel (pixels without a "
            f"surface too), but {count} pixel{'s are' if count > 1 else ' is'} not ({', '.join(seen)}); "
            f"fix it first, e.g. np.clip(np.nan_to_num({name}, nan=1.0), 0, 1)"
        )
    return a


def check_same_shape(name: str, arr: np.ndarray, ref_name: str, shape: tuple[int, ...]) -> None:
    if arr.shape[:2] != tuple(shape[:2]):
        raise InputError(f"{name} has shape {arr.shape}, expected (H, W) = {tuple(shape[:2])} to match {ref_name}")


def check_camera(camera, shape: tuple[int, int]) -> None:
    from .camera import Camera

    if not isinstance(camera, Camera):
        raise InputTypeError(f"camera must be an ibao_cl.Camera, got {type(camera).__name__}")
    if camera.shape != tuple(shape):
        raise InputError(
            f"camera is {camera.width}x{camera.height} (width x height) but depth has shape {tuple(shape)} "
            f"(height, width); they must match"
        )


def real(name: str, value) -> float:
    """``value`` as a float, or an error if it is not a real number."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputTypeError(f"{name} must be a real number, got {value!r}")
    return float(value)


def positive(name: str, value, *, allow_zero: bool = False) -> float:
    """``value`` as a finite float > 0 (or >= 0)."""
    value = real(name, value)
    ok = value >= 0 if allow_zero else value > 0
    if not (ok and np.isfinite(value)):
        raise InputError(f"{name} must be a finite number {'>=' if allow_zero else '>'} 0, got {value!r}")
    return value


def finite(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not np.isfinite(float(value)):
        raise InputError(f"{name} must be a finite real number, got {value!r}")
    return float(value)


def bounded(name: str, value, bounds: tuple[float, float], *, unit: str = "", open_low: bool = False,
            hint: str = "") -> float:
    """``value`` as a float in ``[lo, hi]`` (``(lo, hi]`` with ``open_low``), one of the ranges above.

    ``unit`` (e.g. "world units") follows the interval in the message, and
    ``hint`` (how to get into range) ends it.
    """
    lo, hi = bounds
    value = real(name, value)
    ok = (lo < value if open_low else lo <= value) and value <= hi  # NaN fails
    if not ok:
        interval = f"{'(' if open_low else '['}{lo:g}, {hi:g}]" + (f" {unit}" if unit else "")
        raise InputError(f"{name} must be a finite number in {interval}, got {value!r}" + (f"; {hint}" if hint else ""))
    return value


#: Final exponents (``power`` of IBAO, SSAO and HBAO) are whole numbers of eighths in (0, 8]: the
#: kernels compute x^power as x^whole times x^(1/2), x^(1/4), x^(1/8) as the eighths say -- products
#: and square roots only, so that the NumPy twins reproduce them bit for bit; power = 1 is x itself.
POWER_STEPS = 8
POWER_RANGE = (0.0, 8.0)


def eighths(name: str, value) -> float:
    """``value`` as a float in ``(0, 8]`` that is a whole number of eighths (a final exponent)."""
    value = bounded(name, value, POWER_RANGE, open_low=True)
    if value * POWER_STEPS != round(value * POWER_STEPS):
        raise InputError(f"{name} must be a whole number of eighths (1, 1.125, 1.25, ...), got {value!r}")
    return value


def power_parts(power: float) -> tuple[int, int]:
    """A checked final exponent (:func:`eighths`) as the kernels take it: (whole, eighths)."""
    return divmod(int(round(power * POWER_STEPS)), POWER_STEPS)


def boolean(name: str, value) -> bool:
    """``value`` as a bool: True or False (a NumPy bool too), nothing else."""
    if not isinstance(value, (bool, np.bool_)):
        raise InputTypeError(f"{name} must be True or False, got {type(value).__name__} {value!r}")
    return bool(value)


def integer(name: str, value, lo: int, hi: int) -> int:
    """``value`` as an int in ``[lo, hi]``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InputTypeError(f"{name} must be an integer, got {value!r}")
    if not lo <= int(value) <= hi:
        raise InputError(f"{name} must be between {lo} and {hi}, got {value!r}")
    return int(value)


#: Side of a method's noise tile, pixels (SSAO's rotations, HBAO's and SSRT's turns and jitters), and
#: the largest seed of the tables drawn for it (an int32).
MAX_TILE = 64
MAX_SEED = 2**31 - 1


def ao_radius(value) -> float:
    """The AO radius R, world units within :data:`RADIUS_RANGE` (out of range: the rescaling hint)."""
    return bounded("radius", value, RADIUS_RANGE, unit="world units", hint=RESCALE_HINT)


def tile_side(value) -> int:
    """``tile``, the side of a method's noise tile: 1 to :data:`MAX_TILE` pixels."""
    return integer("tile", value, 1, MAX_TILE)


def seed(value) -> int:
    """``seed`` of a method's random tables: 0 to :data:`MAX_SEED`."""
    return integer("seed", value, 0, MAX_SEED)


def power_of_two(name: str, value) -> int:
    """``value`` as an int that is a positive power of two (cache lines, sectors, texels, tiles)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1 or value & (value - 1):
        raise InputError(f"{name} must be a positive power of two, got {value!r}")
    return int(value)


def nonnegative_integers(values, name: str, *, scalar_ok: bool = False) -> np.ndarray:
    """``values`` (a 1-D array, or a scalar if ``scalar_ok``) as a 1-D int64 array of integers >= 0."""
    try:
        arr = np.asarray(values)
    except Exception as exc:
        raise InputTypeError(f"{name} must be an integer array, got {type(values).__name__}: {exc}") from None
    arr = arr.reshape(-1) if arr.ndim == 0 and scalar_ok else arr
    if arr.ndim != 1:
        raise InputError(f"{name} must be 1-D, got shape {arr.shape}")
    if arr.size and (arr.dtype == bool or arr.dtype.kind not in "iu"):
        raise InputTypeError(f"{name} must hold integers, got dtype {arr.dtype}")
    arr = arr.astype(np.int64, copy=False)
    if arr.size and arr.min() < 0:
        raise InputError(f"{name} must be >= 0, got minimum {int(arr.min())}")
    return arr
