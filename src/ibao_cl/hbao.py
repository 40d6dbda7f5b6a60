"""Horizon-based ambient occlusion (Bavoil, Sainz & Dimitrov 2008) -- host side of ``kernels/hbao.cl``."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ._docs import shared_parameters
from . import _checks
from .bilateral import DEPTH_TOLERANCE as BLUR_DEPTH_TOLERANCE, RADIUS as BLUR_RADIUS
from .bilateral import Filtered, filtered_method
from .camera import Camera
from .frame import DeviceFrame
from .pipeline import run

MAX_SAMPLES = 256
MAX_DIRECTIONS = 64
#: Seed of the noise tile (rotations and jitter).
DEFAULT_SEED = 2011
#: Defaults, chosen on the tuning split of bench/quality_suite.py (the procedural scenes and Sponza,
#: 320x180, 1024-ray references, R = 0.5 and 1 m, 16 samples; coordinate search of the mean RMSE):
#: 0.0403 here.  The optimum is flat: bias 0 to 0.05 rad and falloff 0.02 to 0.05 lie within
#: 0.0002 (the tile's seed alone moves it by 0.001); the bias stays as the talk's guard against
#: faceted meshes.  Along each line: directions 1 / 4 / 8 give 0.054 / 0.048 / 0.066 (two
#: directions, one line through the pixel, of NS / 2 steps each beat many short ones at a fixed
#: fetch budget: the horizon is found more exactly, and the 4x4 tile with the filter supplies the
#: other azimuths); falloff 1, the talk's W = 1 - r^2/R^2, 0.062 (too bright); bias 0.2 / 0.52 rad
#: (30 degrees) 0.042 / 0.054; strength 0.9 / 1.2 0.044 / 0.043, so the estimator needs no gain;
#: blur radius 1 / 3 0.048 / 0.042.  Then the final exponent A' = A ** power was tuned with the
#: strength it trades against (docs/TUNING.md, "Final power for SSAO and HBAO"; R = 1, 16 samples):
#: strength 0.85 with power 1.375 lowers the tuning RMSE 0.0437 -> 0.0424 and raises r
#: 0.935 -> 0.937, from strength 1 and power 1 (the estimator itself).
DIRECTIONS = 2
BIAS = 0.05
FALLOFF = 0.02
STRENGTH = 0.85
POWER = 1.375
#: The tangent bias is an angle above the tangent plane, radians.
BIAS_RANGE = (0.0, math.pi / 2)
#: Width of the attenuation as a fraction of R^2: 1 is the talk's W = 1 - r^2/R^2; below 1e-3 it
#: is the hard cut already (and 1 / (falloff R^2) must stay finite at the smallest radius).
FALLOFF_RANGE = (1e-3, 1.0)


@functools.lru_cache(maxsize=None)
def direction_table(directions: int) -> np.ndarray:
    """``(ND, 2)`` float32 ``(cos, sin)`` of the base angles ``2 pi k / ND`` (image pixels, +y down)."""
    angles = 2.0 * np.pi * np.arange(directions) / directions
    table = np.stack([np.cos(angles), np.sin(angles)], axis=-1).astype(np.float32)
    table.setflags(write=False)
    return table


@functools.lru_cache(maxsize=None)
def noise_tile(size: int, directions: int, seed: int = DEFAULT_SEED) -> np.ndarray:
    """``(size * size, 3)`` float32 ``(cos, sin, jitter)`` per pixel of the tile, row-major.

    The rotation turns the ND base directions by ``2 pi rot / ND``, ``rot`` a
    fraction of one sector; the jitter (in [0, 1)) shifts the ray march's
    steps by that fraction of a step.  Both are stratified over the tile --
    each of the ``size^2`` strata of [0, 1) once -- in two independent shuffled
    orders, so that the tile covers the sector and the step evenly and the
    bilateral filter, whose window covers the tile, averages them.
    """
    rng = np.random.default_rng(seed)
    count = size * size
    rot = (rng.permutation(count) + rng.uniform(0.0, 1.0, count)) / count
    jitter = (rng.permutation(count) + rng.uniform(0.0, 1.0, count)) / count
    angle = 2.0 * np.pi * rot / directions
    tile = np.stack([np.cos(angle), np.sin(angle), jitter], axis=-1).astype(np.float32)
    tile.setflags(write=False)
    return tile


@dataclass(frozen=True)
class HBAOParams:
    """Checked parameters of one raw HBAO pass (see :func:`hbao`)."""

    radius: float
    samples: int
    directions: int  #: directions used: at most ``samples``
    bias: float
    falloff: float
    strength: float
    tile: int
    seed: int
    power: float = POWER

    @classmethod
    def check(cls, *, radius=1.0, samples=16, directions=DIRECTIONS, bias=BIAS, falloff=FALLOFF,
              strength=STRENGTH, tile=4, seed=DEFAULT_SEED, power=POWER) -> HBAOParams:
        """Checked parameters; the defaults are :func:`hbao`'s."""
        samples = _checks.integer("samples", samples, 1, MAX_SAMPLES)
        return cls(
            radius=_checks.ao_radius(radius),
            samples=samples,
            directions=min(_checks.integer("directions", directions, 1, MAX_DIRECTIONS), samples),
            bias=_checks.bounded("bias", bias, BIAS_RANGE, unit="radians"),
            falloff=_checks.bounded("falloff", falloff, FALLOFF_RANGE),
            strength=_checks.bounded("strength", strength, _checks.GAIN_RANGE),
            tile=_checks.tile_side(tile),
            seed=_checks.seed(seed),
            power=_checks.eighths("power", power),
        )

    @property
    def power_parts(self) -> tuple[int, int]:
        """The final exponent as (whole, eighths)."""
        return _checks.power_parts(self.power)

    def defines(self) -> dict:
        return {"NS": self.samples, "ND": self.directions, "TILE": self.tile}

    @property
    def steps(self) -> tuple[int, ...]:
        """Steps of each direction: ``samples`` spread over the directions, the first ones one more."""
        base, extra = divmod(self.samples, self.directions)
        return tuple(base + (k < extra) for k in range(self.directions))


def hbao_trace_stride(frame: DeviceFrame, params: HBAOParams) -> int:
    """Trace slots per work-item of the ``hbao`` kernel: its depth and normal, then one per sample."""
    return 2 + params.samples


def enqueue_hbao(frame: DeviceFrame, params: HBAOParams, out, *, trace=None, wait_for=None):
    """Enqueue the raw HBAO kernel on ``frame`` writing into device buffer ``out``; returns the event."""
    rt = frame.runtime
    directions = rt.constant("hbao:directions", direction_table(params.directions))
    noise = rt.constant("hbao:noise", noise_tile(params.tile, params.directions, params.seed))
    power_whole, power_eighths = params.power_parts
    return frame.launch(
        "hbao", "hbao.cl", "hbao",
        frame.depth, frame.normals, out, directions, noise, *frame.camera_args(),
        np.float32(params.radius), np.float32(params.bias), np.float32(math.cos(2.0 * params.bias)),
        np.float32(math.sin(2.0 * params.bias)), np.float32(params.falloff), np.float32(params.strength),
        np.int32(power_whole), np.int32(power_eighths),
        defines=params.defines(), trace=trace, trace_stride=hbao_trace_stride(frame, params), wait_for=wait_for,
    )


enqueue_hbao_method = filtered_method(enqueue_hbao, "hbao")


@shared_parameters
def hbao(
    depth: np.ndarray,
    camera: Camera,
    *,
    normals: np.ndarray | None = None,
    radius: float = 1.0,
    samples: int = 16,
    directions: int = DIRECTIONS,
    bias: float = BIAS,
    falloff: float = FALLOFF,
    strength: float = STRENGTH,
    power: float = POWER,
    blur: bool = True,
    blur_radius: int = BLUR_RADIUS,
    depth_tolerance: float = BLUR_DEPTH_TOLERANCE,
    tile: int = 4,
    seed: int = DEFAULT_SEED,
    device=None,
    guard: tuple[int, int] = (0, 0),
) -> np.ndarray:
    """Horizon-based ambient occlusion of a depth map (Bavoil, Sainz & Dimitrov 2008).

    For each pixel, ray-marches the depth buffer along ``directions`` screen
    directions turned by a tiled per-pixel rotation, with a jittered start,
    and tracks the horizon of each: every rise of the horizon within the
    radius adds the occlusion of the arc it covers, attenuated with the
    distance.  HBAO's integral is taken with the cosine of the ray-traced
    reference, so the result is the same quantity (kernels/hbao.cl derives
    it).  Then (``blur=True``) the depth-aware bilateral filter
    (:func:`ibao_cl.bilateral`) removes the noise of the rotation, as the
    talk's cross-bilateral blur does.

    Parameters
    ----------
    {{depth}}
    {{camera}}
    {{normals}}
    radius : float
        AO radius R in world units, 1e-6 to 1e8: occluders farther than R do
        not count; the march covers ``R * fy / d`` pixels.
    samples : int
        Depth fetches per pixel, 1 to 256: ``directions`` x steps (the first
        ``samples % directions`` directions take one step more).
    directions : int
        Directions marched per pixel, 1 to 64 (at most ``samples`` are used).
        The default 2, one line through the pixel, measured better than 4 or 8
        at 8 to 32 samples against the reference: longer marches find the
        horizon more exactly, and the 4x4 tile with the filter supplies the
        other azimuths.
    bias : float
        Tangent angle bias in radians, 0 to pi/2: occluders less than this
        above the tangent plane do not count (the talk's angle bias, against
        self-occlusion by facets and texel rounding).
    falloff : float
        Width of the distance attenuation, ``W(r) = sat((1 - r^2/R^2) /
        falloff)``, 1e-3 to 1: 1 is the talk's ``W = 1 - r^2/R^2``; small
        values approach the reference's hard cut at R (0.02, the default,
        measured best; 1 costs 0.02 RMSE).
    strength : float
        Multiplier of the occlusion, ``A = sat(1 - strength * occlusion)``,
        0 to 1e6 (1: the estimator as it is, which measured best without
        the exponent; the default 0.85 was tuned with ``power`` 1.375).
    power : float
        Final contrast exponent, ``A' = A ** power`` (XeGTAO's final value
        power), a whole number of eighths in (0, 8] (computed with square
        roots, bit for bit with the tests' NumPy twin); applied to the raw
        pass, before the filter (which measured better than after it).
        1 leaves A unchanged; the default 1.375 was tuned with ``strength``
        (docs/TUNING.md, "Final power for SSAO and HBAO").
    {{blur}}
    {{blur_radius}}
    {{depth_tolerance}}
    tile : int
        Side of the noise tile in pixels (rotation and jitter per pixel).
    seed : int
        Seed of the noise tile (output is deterministic).
    {{device}}
    {{guard}}

    Returns
    -------
    (H, W) float32 ndarray
        Ambient accessibility in [0, 1] (1 = open), docs/CONVENTIONS.md section 1.

    References
    ----------
    L. Bavoil, M. Sainz, R. Dimitrov, "Image-Space Horizon-Based Ambient
    Occlusion", SIGGRAPH 2008 talk.
    L. Bavoil, M. Sainz, "Image-Space Horizon-Based Ambient Occlusion",
    ShaderX7, ch. 6.2, 2009.
    """
    sampling = HBAOParams.check(radius=radius, samples=samples, directions=directions, bias=bias, falloff=falloff,
                                strength=strength, tile=tile, seed=seed, power=power)
    params = Filtered.check(sampling, blur=blur, blur_radius=blur_radius, depth_tolerance=depth_tolerance)
    return run(enqueue_hbao_method, params, depth, camera, normals, device=device, guard=guard, tag="hbao")
