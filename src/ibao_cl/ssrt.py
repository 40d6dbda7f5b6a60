"""Screen-space ray-traced AO: the limit of one depth layer -- host side of ``kernels/ssrt.cl``.

A brute-force ray march of the depth buffer with cosine-weighted rays, exact
about what it assumes (one layer, planar texels, occluders ``thickness``
deep, nothing outside the image).  It is a reference, not a fast method: the
comparisons show how far each method is from what a single depth layer
allows, where the mesh-based reference shows how far they are from the truth.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ._docs import shared_parameters
from . import _checks
from .camera import Camera
from .frame import DeviceFrame
from .hbao import noise_tile
from .pipeline import run

#: Defaults: 64 cosine-weighted rays of 24 steps each, occluders half the radius deep (the march the
#: quality figures call the ray-march limit).
RAYS = 64
STEPS = 24
THICKNESS_FRACTION = 0.5
TILE = 4
DEFAULT_SEED = 2019
MAX_RAYS = 1024
#: Any positive depth up to the largest radius: the default, R / 2, is below the smallest radius itself.
THICKNESS_RANGE = (0.0, 1e8)
MAX_STEPS = 256
#: The golden ratio: the Fibonacci spiral's azimuth advances by 2 pi / GOLDEN^2 per ray.
GOLDEN = (1.0 + math.sqrt(5.0)) / 2.0


@functools.lru_cache(maxsize=None)
def ray_table(rays: int) -> np.ndarray:
    """``(rays, 3)`` float32 unit directions about +z, cosine-weighted and stratified (a Fibonacci spiral).

    Ray ``k`` has ``sin^2(theta) = (k + 1/2) / rays`` -- equal steps of the
    cosine-weighted measure, whose CDF in ``sin^2 theta`` is uniform -- and
    azimuth ``2 pi k / GOLDEN^2``, so every ray carries weight ``1 / rays``.
    """
    k = np.arange(rays, dtype=np.float64)
    sin2 = (k + 0.5) / rays
    azimuth = 2.0 * np.pi * k / GOLDEN**2
    r = np.sqrt(sin2)
    table = np.stack([r * np.cos(azimuth), r * np.sin(azimuth), np.sqrt(1.0 - sin2)], axis=-1).astype(np.float32)
    table.setflags(write=False)
    return table


@dataclass(frozen=True)
class SSRTParams:
    """Checked parameters of the ray march (see :func:`ssrt`)."""

    radius: float
    rays: int
    steps: int
    thickness: float
    tile: int
    seed: int

    @classmethod
    def check(cls, *, radius=1.0, rays=RAYS, steps=STEPS, thickness=None, tile=TILE,
              seed=DEFAULT_SEED) -> SSRTParams:
        """Checked parameters; the defaults are :func:`ssrt`'s (``thickness`` None: half the radius)."""
        radius = _checks.ao_radius(radius)
        thickness = THICKNESS_FRACTION * radius if thickness is None else thickness
        return cls(
            radius=radius,
            rays=_checks.integer("rays", rays, 1, MAX_RAYS),
            steps=_checks.integer("steps", steps, 1, MAX_STEPS),
            thickness=_checks.bounded("thickness", thickness, THICKNESS_RANGE, unit="world units", open_low=True),
            tile=_checks.tile_side(tile),
            seed=_checks.seed(seed),
        )

    def defines(self) -> dict:
        return {"RAYS": self.rays, "STEPS": self.steps, "TILE": self.tile}


def ssrt_trace_stride(frame: DeviceFrame, params: SSRTParams) -> int:
    """Trace slots per work-item of the ``ssrt`` kernel: its depth and normal, then two per ray step."""
    return 2 + 2 * params.rays * params.steps


def enqueue_ssrt(frame: DeviceFrame, params: SSRTParams, out, *, trace=None, wait_for=None):
    """Enqueue the ray march on ``frame`` writing into device buffer ``out``; returns the event."""
    rt = frame.runtime
    rays = rt.constant("ssrt:rays", ray_table(params.rays))
    noise = rt.constant("ssrt:noise", noise_tile(params.tile, 1, params.seed))
    return frame.launch(
        "ssrt", "ssrt.cl", "ssrt",
        frame.depth, frame.normals, out, rays, noise, *frame.camera_args(),
        np.float32(params.radius), np.float32(params.thickness),
        defines=params.defines(), trace=trace, trace_stride=ssrt_trace_stride(frame, params), wait_for=wait_for,
    )


def enqueue_ssrt_method(frame: DeviceFrame, params: SSRTParams, out) -> list:
    """The passes of :func:`ssrt` on a resident frame: the ray march alone."""
    return [enqueue_ssrt(frame, params, out)]


@shared_parameters
def ssrt(
    depth,
    camera: Camera,
    *,
    radius: float = 1.0,
    rays: int = RAYS,
    steps: int = STEPS,
    thickness: float | None = None,
    normals=None,
    tile: int = TILE,
    seed: int = DEFAULT_SEED,
    device=None,
    guard: tuple[int, int] = (0, 0),
) -> np.ndarray:
    """Screen-space ray-traced ambient occlusion: what one depth layer allows.

    Marches ``rays`` cosine-weighted rays per pixel, ``steps`` points each
    over the AO radius, through the depth buffer, and returns the fraction
    that meet no occluder.  It assumes (``kernels/ssrt.cl`` derives each
    step): the depth buffer's one layer is the whole scene; each texel is a
    planar patch through its point with its normal; every surface is a slab
    ``thickness`` deep along the line of sight; nothing lies outside the
    image.  It is the limit the fast methods approach, and costs
    ``2 rays steps`` fetches per pixel (about 100x a 16-sample method at the
    defaults): a reference for comparisons, not a method for frames.

    Parameters
    ----------
    {{depth}}
    {{camera}}
    radius : float
        AO radius R in world units: how far each ray is marched; 1e-6 to 1e8.
    rays : int
        Cosine-weighted rays per pixel, 1 to 1024 (a Fibonacci spiral turned
        per pixel by a ``tile`` x ``tile`` noise tile).
    steps : int
        Points per ray, 1 to 256, evenly spaced over (0, R) with a per-pixel jitter.
    thickness : float, optional
        How deep every surface is behind what the depth buffer shows, world
        units along the line of sight; default half the radius.
    {{normals}}
    tile : int
        Side of the noise tile of ray turns and step jitter, pixels.
    seed : int
        Seed of the noise tile (output is deterministic).
    {{device}}
    {{guard}}

    Returns
    -------
    (H, W) float32 ndarray
        Ambient accessibility in [0, 1] (1 = open), in steps of ``1 / rays``.

    References
    ----------
    M. McGuire, M. Mara, "Efficient GPU Screen-Space Ray Tracing", JCGT 3(4), 2014.
    T. Duff et al., "Building an Orthonormal Basis, Revisited", JCGT 6(1), 2017.
    """
    params = SSRTParams.check(radius=radius, rays=rays, steps=steps, thickness=thickness, tile=tile, seed=seed)
    return run(enqueue_ssrt_method, params, depth, camera, normals, device=device, guard=guard, tag="ssrt")
