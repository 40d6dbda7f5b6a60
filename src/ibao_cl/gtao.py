"""Ground-truth-based ambient occlusion (GTAO; Jimenez et al. 2016, as Intel's XeGTAO) -- host of ``kernels/gtao.cl``.

The kernel file also holds VBAO (:mod:`ibao_cl.vbao`), GTAO with a
visibility bitmask, as its ``VBAO`` build switch; the helpers here (how
``samples`` splits into slices and steps, the slice directions, the noise
tile, the launch) serve both.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ._docs import shared_parameters
from . import _checks
from .bilateral import DEPTH_TOLERANCE as BLUR_DEPTH_TOLERANCE, RADIUS as BLUR_RADIUS
from .bilateral import Filtered, filtered_method
from .camera import Camera
from .errors import InputError
from .frame import DeviceFrame
from .pipeline import run

MAX_SAMPLES = 256
#: Sides of the noise tile the kernels accept (Bayer matrices are powers of two).
TILES = (1, 2, 4, 8)
#: Golden-ratio step of the tile's step jitter (a rank-1 lattice with the slice turns).
GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0

#: Defaults measured against the 1024-ray references of the quality suite's
#: tuning scenes (bench/quality_suite.py: nave, spheres, stairs, crease and
#: three Sponza views at R = 0.5 and 1, 16 samples; see :func:`gtao`): the
#: falloff range as a fraction of R (XeGTAO: 0.615; 0.05 is nearly the
#: reference's hard cut at R) and the final exponent (XeGTAO: 2.2).  XeGTAO's
#: thin-occluder compensation is not offered: every value > 0 scored worse
#: (docs/TUNING.md, "Kernel switches removed").  The falloff was re-tuned to
#: 0.02 with the furnished living room among the tuning scenes (docs/TUNING.md,
#: "Re-tuning with furnished rooms"; 0.05 before).
FALLOFF = 0.02
POWER = 1.3
#: Steps per side of a slice beyond which samples go to more slices instead:
#: the horizon of a slice needs its steps (one slice of 8 steps beat 4 slices
#: of 2 at 16 samples by 0.02 RMSE); the tile's slice turns and the filter
#: supply the directions.
MAX_STEPS = 16


def split_samples(samples, steps=None) -> tuple[int, int]:
    """``(slices, steps)`` with ``slices * steps * 2 == samples``: how the depth fetches are spent.

    ``steps`` (per side of each slice) defaults to the largest divisor of
    ``samples / 2`` that is at most :data:`MAX_STEPS`: up to 32 samples one
    slice (16 samples: 1 slice x 8 steps), 64 samples 2 x 16, 256 samples
    8 x 16.  (XeGTAO's presets spend more on slices -- 2 x 2, 3 x 3, 9 x 3 --
    because its temporal noise supplies the steps' variety.)
    """
    samples = _checks.integer("samples", samples, 2, MAX_SAMPLES)
    if samples % 2:
        raise InputError(f"samples must be even (each step reads both sides of its slice), got {samples}")
    pairs = samples // 2
    if steps is None:
        steps = max(k for k in range(1, min(pairs, MAX_STEPS) + 1) if pairs % k == 0)
    steps = _checks.integer("steps", steps, 1, pairs)
    if pairs % steps:
        raise InputError(
            f"steps must divide samples / 2 = {pairs} (samples = slices x steps x 2), got steps={steps}"
        )
    return pairs // steps, steps


@functools.lru_cache(maxsize=None)
def slice_directions(slices: int) -> np.ndarray:
    """``(slices, 2)`` float32: (cos, sin) of the base slice angles ``k pi / slices``."""
    angles = np.arange(slices) * (np.pi / slices)
    table = np.stack([np.cos(angles), np.sin(angles)], axis=-1).astype(np.float32)
    table.setflags(write=False)
    return table


@functools.lru_cache(maxsize=None)
def bayer(size: int) -> np.ndarray:
    """The ``size x size`` Bayer (ordered-dither) matrix of the ranks ``0 .. size^2 - 1``."""
    matrix = np.zeros((1, 1), dtype=np.int64)
    while matrix.shape[0] < size:
        matrix = np.block([[4 * matrix, 4 * matrix + 2], [4 * matrix + 3, 4 * matrix + 1]])
    return matrix


@functools.lru_cache(maxsize=None)
def noise_tile(tile: int, slices: int) -> np.ndarray:
    """``(tile * tile, 3)`` float32 per tile texel: (cos, sin) of its slice turn and its step jitter.

    The texel of Bayer rank ``b`` turns the slices by ``((b + 1/2) / tile^2) pi / slices``
    -- the slice angles of a tile are stratified and neighbours differ most --
    and jitters the steps by ``frac(1/2 + b * golden)``: together the ranks'
    points form a rank-1 lattice in the unit square, so turn and jitter are
    spread jointly.  The bilateral pass over the tile averages the noise.
    """
    ranks = bayer(tile).reshape(-1).astype(np.float64)
    turn = (ranks + 0.5) / (tile * tile) * (np.pi / slices)
    jitter = np.mod(0.5 + ranks * GOLDEN, 1.0)
    table = np.stack([np.cos(turn), np.sin(turn), jitter], axis=-1).astype(np.float32)
    table.setflags(write=False)
    return table


def falloff_terms(radius: float, falloff: float) -> tuple[np.float32, np.float32]:
    """``(-1 / (falloff R), 1 / falloff)``: the fade ``w = sat(|delta| mul + add)`` of the kernels, float32."""
    return np.float32(-1.0 / (falloff * radius)), np.float32(1.0 / falloff)


def _check_tile(tile) -> int:
    tile = _checks.integer("tile", tile, 1, max(TILES))
    if tile not in TILES:
        raise InputError(f"tile must be one of {TILES} (a Bayer matrix), got {tile}")
    return tile


def _check_common(radius, samples, steps, falloff, power, tile) -> dict:
    slices, steps = split_samples(samples, steps)
    falloff = _checks.positive("falloff", falloff)
    if falloff > 1.0:
        raise InputError(f"falloff must be a fraction of the radius in (0, 1], got {falloff!r}")
    return dict(
        radius=_checks.ao_radius(radius),
        samples=slices * steps * 2,
        slices=slices,
        steps=steps,
        falloff=falloff,
        power=_checks.bounded("power", power, _checks.GAIN_RANGE),
        tile=_check_tile(tile),
    )


@dataclass(frozen=True)
class GTAOParams:
    """Checked parameters of one raw GTAO pass (see :func:`gtao`)."""

    radius: float
    samples: int
    slices: int
    steps: int
    falloff: float
    power: float
    tile: int

    @classmethod
    def check(cls, *, radius=1.0, samples=16, steps=None, falloff=FALLOFF, power=POWER, tile=4) -> GTAOParams:
        """Checked parameters; the defaults are :func:`gtao`'s."""
        return cls(**_check_common(radius, samples, steps, falloff, power, tile))

    def defines(self) -> dict:
        return {"NSLICES": self.slices, "NSTEPS": self.steps, "TILE": self.tile, "VBAO": 0}

    def scalar_args(self) -> tuple:
        """The ``gtao`` kernel's float arguments after the camera: radius, falloff terms, power."""
        return (np.float32(self.radius), *falloff_terms(self.radius, self.falloff), np.float32(self.power))


def horizon_trace_stride(frame: DeviceFrame, params) -> int:
    """Trace slots per work-item of the ``gtao`` and ``vbao`` kernels: own depth, own normal, one per sample."""
    return 2 + params.samples


def gtao_trace_stride(frame: DeviceFrame, params: GTAOParams) -> int:
    """Trace slots per work-item of the ``gtao`` kernel (``2 + samples``; kernels/gtao.cl)."""
    return horizon_trace_stride(frame, params)


def enqueue_horizon(kernel_name: str, frame: DeviceFrame, params, out, *, trace=None, wait_for=None):
    """Enqueue ``gtao`` or ``vbao`` (kernels/gtao.cl) for ``params`` into device buffer ``out``; returns the event."""
    rt = frame.runtime
    slices = rt.constant("gtao:slices", slice_directions(params.slices))
    noise = rt.constant("gtao:noise", noise_tile(params.tile, params.slices))
    return frame.launch(
        kernel_name, "gtao.cl", kernel_name,
        frame.depth, frame.normals, out, slices, noise, *frame.camera_args(), *params.scalar_args(),
        defines=params.defines(), trace=trace, trace_stride=horizon_trace_stride(frame, params), wait_for=wait_for,
    )


def enqueue_gtao(frame: DeviceFrame, params: GTAOParams, out, *, trace=None, wait_for=None):
    """Enqueue the raw GTAO kernel on ``frame`` writing into device buffer ``out``; returns the event."""
    return enqueue_horizon("gtao", frame, params, out, trace=trace, wait_for=wait_for)


enqueue_gtao_method = filtered_method(enqueue_gtao, "gtao")


@shared_parameters
def gtao(
    depth: np.ndarray,
    camera: Camera,
    *,
    normals: np.ndarray | None = None,
    radius: float = 1.0,
    samples: int = 16,
    steps: int | None = None,
    falloff: float = FALLOFF,
    power: float = POWER,
    blur: bool = True,
    blur_radius: int = BLUR_RADIUS,
    depth_tolerance: float = BLUR_DEPTH_TOLERANCE,
    tile: int = 4,
    device=None,
    guard: tuple[int, int] = (0, 0),
) -> np.ndarray:
    """Ground-truth-based ambient occlusion (GTAO) of a depth map, as Intel's XeGTAO computes it.

    For each of a few view-space *slices* (planes through the view vector)
    the kernel finds the horizon on both sides of the pixel -- the highest
    direction toward a sample within the radius -- and integrates the
    cosine-weighted visibility between the two horizons in closed form, with
    the pixel's normal projected onto the slice.  Per-pixel slice turns from a
    small tile trade banding for noise, which the bilateral filter
    (:func:`ibao_cl.bilateral`, the package's depth-aware denoise pass)
    removes, as XeGTAO's denoiser does.  The depth buffer is treated as a
    height field (infinitely thick); :func:`ibao_cl.vbao` lets light pass
    behind thin objects.  Algorithm, step by step: ``kernels/gtao.cl``.

    Parameters
    ----------
    {{depth}}
    {{camera}}
    {{normals}}
    radius : float
        AO radius R in world units: the slices reach ``R fx / d`` by
        ``R fy / d`` pixels and samples farther than R from the pixel do not
        occlude.
    samples : int
        Depth fetches per pixel, even, 2 to 256: ``samples = slices x steps x 2``
        (each step reads both sides of its slice).
    steps : int, optional
        Steps per side of each slice; it must divide ``samples / 2``.  Default:
        the largest divisor of ``samples / 2`` not above 16 -- up to 32
        samples a single slice per pixel (16 samples: 1 slice x 8 steps), 64
        samples 2 slices x 16 steps; the slice turns of the tile and the
        filter average the directions.
    falloff : float
        Fraction of R, in (0, 1], over which a sample's weight falls to zero
        before R: each sample's horizon is blended toward the tangent plane's
        by ``sat((R - distance) / (falloff R))`` (XeGTAO's falloff range;
        its default 0.615 scored 0.02 RMSE worse than 0.05 here; the default
        is 0.02).
    power : float
        Exponent of the final value, ``A ** power`` (XeGTAO's final value
        power, 2.2 there; 1 leaves the estimate of A unchanged).  Sparse
        steps miss the highest occluder within R, so the raw estimate is
        bright; 1.3 measured best.
    {{blur}}
    {{blur_radius}}
    {{depth_tolerance}}
    tile : {1, 2, 4, 8}
        Side of the noise tile in pixels (slice turns and step jitter in Bayer
        order; 1 turns no slice).
    {{device}}
    {{guard}}

    Returns
    -------
    (H, W) float32 ndarray
        Ambient accessibility in [0, 1] (1 = open), docs/CONVENTIONS.md section 1.

    References
    ----------
    J. Jimenez, X.-C. Wu, A. Pesce, A. Jarabo, "Practical Real-Time Strategies
    for Accurate Indirect Occlusion", SIGGRAPH 2016 course "Physically Based
    Shading in Theory and Practice" (Activision technical memo ATVI-TR-16-01).
    F. Strugar, XeGTAO, Intel Corporation, 2021, https://github.com/GameTechDev/XeGTAO.
    M. Abramowitz, I. Stegun, Handbook of Mathematical Functions, 4.4.45 (acos).
    """
    sampling = GTAOParams.check(radius=radius, samples=samples, steps=steps, falloff=falloff, power=power, tile=tile)
    params = Filtered.check(sampling, blur=blur, blur_radius=blur_radius, depth_tolerance=depth_tolerance)
    return run(enqueue_gtao_method, params, depth, camera, normals, device=device, guard=guard, tag="gtao")
