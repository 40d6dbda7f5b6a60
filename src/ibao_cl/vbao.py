"""GTAO with a visibility bitmask (VBAO; Therrien, Levesque & Gilet 2023) -- host of ``kernels/gtao.cl``, VBAO = 1.

Slices, steps, noise and falloff are GTAO's (:mod:`ibao_cl.gtao`); instead of
two horizons each slice keeps 32 sectors, and a sample occludes only the
sectors between its front point and a point ``thickness`` behind it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._docs import shared_parameters
from . import _checks
from .bilateral import DEPTH_TOLERANCE as BLUR_DEPTH_TOLERANCE, RADIUS as BLUR_RADIUS
from .bilateral import Filtered, filtered_method
from .camera import Camera
from .frame import DeviceFrame
from .pipeline import run
from .gtao import FALLOFF, _check_common, enqueue_horizon, falloff_terms, horizon_trace_stride

#: Defaults measured against the 1024-ray references of the quality suite's
#: tuning scenes (as :mod:`ibao_cl.gtao`'s; see :func:`vbao`).  On them the
#: error falls as the shell thickens, toward GTAO's (infinitely thick): at
#: 16 samples the steps are too sparse for thin shells to join up, and few
#: of those scenes' objects are thin.  With the furnished living room among
#: the tuning scenes (docs/TUNING.md, "Re-tuning with furnished rooms") 0.75 R
#: scored best (0.5 R before); it still lets light pass behind thinner objects.
THICKNESS_FRACTION = 0.75
VBAO_FALLOFF = FALLOFF
VBAO_POWER = 1.4


@dataclass(frozen=True)
class VBAOParams:
    """Checked parameters of one raw VBAO pass (see :func:`vbao`)."""

    radius: float
    samples: int
    slices: int
    steps: int
    thickness: float
    falloff: float
    power: float
    tile: int

    @classmethod
    def check(cls, *, radius=1.0, samples=16, thickness=None, steps=None, falloff=VBAO_FALLOFF, power=VBAO_POWER,
              tile=4) -> VBAOParams:
        """Checked parameters; the defaults are :func:`vbao`'s (``thickness=None``: ``THICKNESS_FRACTION * radius``)."""
        common = _check_common(radius, samples, steps, falloff, power, tile)
        if thickness is None:
            thickness = THICKNESS_FRACTION * common["radius"]
        thickness = _checks.bounded("thickness", thickness, (0.0, _checks.RADIUS_RANGE[1]), unit="world units",
                                    open_low=True, hint=_checks.RESCALE_HINT)
        return cls(thickness=thickness, **common)

    def defines(self) -> dict:
        return {"NSLICES": self.slices, "NSTEPS": self.steps, "TILE": self.tile, "VBAO": 1}

    def scalar_args(self) -> tuple:
        """The ``vbao`` kernel's float arguments after the camera: radius, falloff terms, thickness, power."""
        return (np.float32(self.radius), *falloff_terms(self.radius, self.falloff), np.float32(self.thickness),
                np.float32(self.power))


def vbao_trace_stride(frame: DeviceFrame, params: VBAOParams) -> int:
    """Trace slots per work-item of the ``vbao`` kernel (``2 + samples``; kernels/gtao.cl)."""
    return horizon_trace_stride(frame, params)


def enqueue_vbao(frame: DeviceFrame, params: VBAOParams, out, *, trace=None, wait_for=None):
    """Enqueue the raw VBAO kernel on ``frame`` writing into device buffer ``out``; returns the event."""
    return enqueue_horizon("vbao", frame, params, out, trace=trace, wait_for=wait_for)


enqueue_vbao_method = filtered_method(enqueue_vbao, "vbao")


@shared_parameters
def vbao(
    depth: np.ndarray,
    camera: Camera,
    *,
    normals: np.ndarray | None = None,
    radius: float = 1.0,
    samples: int = 16,
    thickness: float | None = None,
    steps: int | None = None,
    falloff: float = VBAO_FALLOFF,
    power: float = VBAO_POWER,
    blur: bool = True,
    blur_radius: int = BLUR_RADIUS,
    depth_tolerance: float = BLUR_DEPTH_TOLERANCE,
    tile: int = 4,
    device=None,
    guard: tuple[int, int] = (0, 0),
) -> np.ndarray:
    """Ambient occlusion with a visibility bitmask (VBAO): GTAO that lets light pass behind thin objects.

    The slices, steps and sample fade of :func:`ibao_cl.gtao`, but instead of
    a horizon per side each slice keeps a bitmask of 32 sectors of its
    hemisphere.  Every sample is a segment from its point on the depth buffer
    (the front) to a point ``thickness`` farther along the view vector (the
    back): it marks the sectors between the two directions as occluded, so
    that directions passing behind an object thinner than ``thickness``
    stay open -- columns, railings, chair legs, where a horizon method
    darkens everything below the object.  The sectors are spaced evenly in the
    slice's cosine-weighted measure (the paper spaces them evenly in angle),
    so that the free bits estimate the package's cosine-weighted A directly.
    As ``thickness`` grows the result tends to GTAO's.  The bilateral filter
    (:func:`ibao_cl.bilateral`) removes the noise of the tile.  Algorithm, step
    by step: ``kernels/gtao.cl``.

    Parameters
    ----------
    {{depth}}
    {{camera}}
    {{normals}}
    radius : float
        AO radius R in world units (as :func:`ibao_cl.gtao`).
    samples : int
        Depth fetches per pixel, even, 2 to 256: ``samples = slices x steps x 2``.
    thickness : float, optional
        Assumed thickness of every surface along the view direction, world
        units (> 0); default ``THICKNESS_FRACTION * radius`` (0.75 R, chosen
        on the quality suite: thinner shells leave gaps between sparse steps
        and score worse on scenes without thin objects; around railings and
        poles thinner is closer to the truth).
    steps : int, optional
        Steps per side of each slice (divides ``samples / 2``); default as
        :func:`ibao_cl.gtao` (16 samples: 1 slice x 8 steps).
    falloff : float
        Fraction of R, in (0, 1], over which a sample fades before R; a fading
        sample's front and back directions are both blended toward the tangent
        plane, as GTAO's horizon.
    power : float
        Exponent of the final value, ``A ** power`` (1 leaves A unchanged;
        1.4 measured best).
    {{blur}}
    {{blur_radius}}
    {{depth_tolerance}}
    tile : {1, 2, 4, 8}
        Side of the noise tile in pixels.
    {{device}}
    {{guard}}

    Returns
    -------
    (H, W) float32 ndarray
        Ambient accessibility in [0, 1] (1 = open), docs/CONVENTIONS.md section 1.

    References
    ----------
    O. Therrien, Y. Levesque, G. Gilet, "Screen Space Indirect Lighting with
    Visibility Bitmask", 2023, arXiv:2301.11376.
    J. Jimenez, X.-C. Wu, A. Pesce, A. Jarabo, "Practical Real-Time Strategies
    for Accurate Indirect Occlusion", SIGGRAPH 2016 course notes.
    """
    sampling = VBAOParams.check(radius=radius, samples=samples, thickness=thickness, steps=steps, falloff=falloff,
                                power=power, tile=tile)
    params = Filtered.check(sampling, blur=blur, blur_radius=blur_radius, depth_tolerance=depth_tolerance)
    return run(enqueue_vbao_method, params, depth, camera, normals, device=device, guard=guard, tag="vbao")
