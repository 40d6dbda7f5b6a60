"""Traditional SSAO (Sajko & Mihajlovic, section IV) -- host side of ``kernels/ssao.cl``."""

from __future__ import annotations

import functools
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
#: Sample directions keep at least this cosine to the tangent plane's normal
#: (about 81 degrees from it), so that no sample skims its own surface.
MIN_ELEVATION_COS = 0.15
#: Seed of the fixed sample kernel and rotation tile.
DEFAULT_SEED = 2011
#: Side of the rotation tile, pixels.
TILE = 4
#: Defaults measured against the ray-traced reference (README, "Defaults"):
#: the constant depth bias as a fraction of the radius (the slope-scaled term
#: of kernels/ssao.cl does the rest), the gain on the occluded fraction and the
#: final exponent A' = A ** power, tuned together on the quality suite's tuning
#: scenes (docs/TUNING.md, "Final power for SSAO and HBAO": RMSE 0.080 -> 0.070,
#: r 0.848 -> 0.861 at R = 1; before the exponent, intensity 2 and power 1).
BIAS_FRACTION = 0.0
INTENSITY = 0.75
POWER = 3.25  # re-tuned with the furnished living room among the tuning scenes (docs/TUNING.md)


@functools.lru_cache(maxsize=None)
def hemisphere_kernel(samples: int, seed: int = DEFAULT_SEED) -> np.ndarray:
    """The fixed SSAO sample kernel: ``(N, 3)`` float32 points in the unit hemisphere (z > 0).

    Directions are uniform over the cap ``z >= MIN_ELEVATION_COS``; point k
    lies at distance ``lerp(0.1, 1, ((k + u_k) / N)^2)`` from the centre
    (``u_k`` uniform in [0, 1)), so that more samples lie near the centre
    (docs/CONVENTIONS.md section 2; J. Chapman, "SSAO Tutorial", 2011) and the reach of
    the kernel is stratified: it does not depend on the luck of the draw for
    each N.  Deterministic for a seed.
    """
    rng = np.random.default_rng(seed)
    z = rng.uniform(MIN_ELEVATION_COS, 1.0, samples)
    phi = rng.uniform(0.0, 2.0 * np.pi, samples)
    ring = np.sqrt(1.0 - z * z)
    directions = np.stack([ring * np.cos(phi), ring * np.sin(phi), z], axis=-1)
    strata = (np.arange(samples) + rng.uniform(0.0, 1.0, samples)) / samples
    lengths = 0.1 + 0.9 * strata**2
    points = (directions * lengths[:, None]).astype(np.float32)
    points.setflags(write=False)
    return points


@functools.lru_cache(maxsize=None)
def rotation_tile(size: int, seed: int = DEFAULT_SEED) -> np.ndarray:
    """``(size * size, 2)`` float32 (cos, sin) pairs: evenly spaced angles in a shuffled order.

    Tiled over the image it rotates each pixel's kernel about its normal, so
    that neighbouring pixels sample differently (Mittring 2007) and the
    bilateral pass can average the noise away.
    """
    rng = np.random.default_rng(seed + 1)
    count = size * size
    angles = (rng.permutation(count) + rng.uniform(0.0, 1.0, count)) * (2.0 * np.pi / count)
    tile = np.stack([np.cos(angles), np.sin(angles)], axis=-1).astype(np.float32)
    tile.setflags(write=False)
    return tile


@dataclass(frozen=True)
class SSAOParams:
    """Checked parameters of one raw SSAO pass (see :func:`ssao`)."""

    radius: float
    samples: int
    bias: float
    intensity: float
    tile: int
    seed: int
    power: float = POWER

    @classmethod
    def check(cls, *, radius=1.0, samples=16, bias=None, intensity=INTENSITY, power=POWER, tile=TILE,
              seed=DEFAULT_SEED) -> SSAOParams:
        """Checked parameters; the defaults are :func:`ssao`'s (tuned: README, "Defaults")."""
        radius = _checks.ao_radius(radius)
        if bias is None:
            bias = BIAS_FRACTION * radius
        else:
            bias = _checks.bounded("bias", bias, _checks.SSAO_BIAS_RANGE, unit="world units", hint=_checks.RESCALE_HINT)
        return cls(
            radius=radius,
            samples=_checks.integer("samples", samples, 1, MAX_SAMPLES),
            bias=bias,
            intensity=_checks.bounded("intensity", intensity, _checks.GAIN_RANGE),
            tile=_checks.tile_side(tile),
            seed=_checks.seed(seed),
            power=_checks.eighths("power", power),
        )

    @property
    def power_parts(self) -> tuple[int, int]:
        """The final exponent as (whole, eighths)."""
        return _checks.power_parts(self.power)


def ssao_trace_stride(frame: DeviceFrame, params: SSAOParams) -> int:
    """Trace slots per work-item of the ``ssao`` kernel: its own depth and normal, then one per sample."""
    return 2 + params.samples


def enqueue_ssao(frame: DeviceFrame, params: SSAOParams, out, *, trace=None, wait_for=None):
    """Enqueue the raw SSAO kernel on ``frame`` writing into device buffer ``out``; returns the event."""
    rt = frame.runtime
    points = rt.constant("ssao:kernel", hemisphere_kernel(params.samples, params.seed))
    tile = rt.constant("ssao:tile", rotation_tile(params.tile, params.seed))
    power_whole, power_eighths = params.power_parts
    return frame.launch(
        "ssao", "ssao.cl", "ssao",
        frame.depth, frame.normals, out, points, tile, *frame.camera_args(),
        np.float32(params.radius), np.float32(params.bias), np.float32(params.intensity),
        np.int32(power_whole), np.int32(power_eighths),
        defines={"NS": params.samples, "TILE": params.tile}, trace=trace,
        trace_stride=ssao_trace_stride(frame, params), wait_for=wait_for,
    )


enqueue_ssao_method = filtered_method(enqueue_ssao, "ssao")


@shared_parameters
def ssao(
    depth: np.ndarray,
    camera: Camera,
    *,
    normals: np.ndarray | None = None,
    radius: float = 1.0,
    samples: int = 16,
    bias: float | None = None,
    intensity: float = INTENSITY,
    power: float = POWER,
    blur: bool = True,
    blur_radius: int = BLUR_RADIUS,
    depth_tolerance: float = BLUR_DEPTH_TOLERANCE,
    tile: int = TILE,
    seed: int = DEFAULT_SEED,
    device=None,
    guard: tuple[int, int] = (0, 0),
) -> np.ndarray:
    """Traditional screen-space ambient occlusion of a depth map (section IV).

    Places a fixed kernel of 3-D points in each pixel's normal-oriented
    hemisphere, rotated by a tiled random rotation, projects them and tests
    them against the depth buffer; then (``blur=True``) removes the noise of
    the rotation with a depth-aware bilateral filter, the full traditional
    pipeline of the paper's Fig. 3.

    Parameters
    ----------
    {{depth}}
    {{camera}}
    {{normals}}
    radius : float
        AO radius R in world units: the hemisphere the samples fill
        (projected, ``R * fy / d`` pixels); 1e-6 to 1e8.
    samples : int
        Samples per pixel N, 1 to 256 (section VI, Fig. 5).
    bias : float, optional
        Depth difference in world units by which a stored surface must lie in
        front of a sample point to occlude it, on top of the kernel's
        slope-scaled bias, 0 to 1e8; default ``BIAS_FRACTION * radius`` (0:
        the slope-scaled term alone, which measured best).
    intensity : float
        Multiplier of the occluded fraction, ``A = sat(1 - intensity * sum / N)``;
        0 to 1e6.  The default 0.75 was tuned with ``power`` (3.25);
        ``intensity=2, power=1`` gives the output of the library before the
        exponent existed, bit for bit.
    power : float
        Final contrast exponent, ``A' = A ** power`` (XeGTAO's final value
        power), a whole number of eighths in (0, 8] (computed with square
        roots, bit for bit with the tests' NumPy twin); applied to the raw
        pass, before the filter, where it costs three square roots per
        pixel and measured as well as after it.  1 leaves A unchanged;
        the default 3.25 was tuned with ``intensity`` (docs/TUNING.md,
        "Final power for SSAO and HBAO").
    {{blur}}
    {{blur_radius}}
    {{depth_tolerance}}
    tile : int
        Side of the rotation tile in pixels (section IV: randomized sampling).
    seed : int
        Seed of the sample kernel and the rotation tile (output is deterministic).
    {{device}}
    {{guard}}

    Returns
    -------
    (H, W) float32 ndarray
        Ambient accessibility in [0, 1] (1 = open), docs/CONVENTIONS.md section 1.

    References
    ----------
    M. Mittring, "Finding Next Gen -- CryEngine 2", SIGGRAPH 2007 course notes.
    D. Fillion, R. McNaughton, "StarCraft II: Effects and Techniques",
    SIGGRAPH 2008 course notes.
    """
    sampling = SSAOParams.check(radius=radius, samples=samples, bias=bias, intensity=intensity, power=power,
                                tile=tile, seed=seed)
    params = Filtered.check(sampling, blur=blur, blur_radius=blur_radius, depth_tolerance=depth_tolerance)
    return run(enqueue_ssao_method, params, depth, camera, normals, device=device, guard=guard, tag="ssao")
