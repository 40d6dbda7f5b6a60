"""Depth encodings converted to linear view depth at the API edge (docs/CONVENTIONS.md §1).

Kernels only ever see linear view depth ``d = -z_view``; every other encoding is
converted here.  Pixels without geometry come out as ``+inf``.
"""

from __future__ import annotations

import numpy as np

from ._checks import as_image
from .camera import Camera
from .errors import InputError

CONVENTIONS = ("gl", "d3d", "reversed")


def linearize_depth(z: np.ndarray, near: float, far: float, convention: str) -> np.ndarray:
    """Linear view depth from a hardware depth buffer.

    Parameters
    ----------
    z : array_like
        Depth-buffer values.
    near, far : float
        Clip-plane distances in world units, ``0 < near < far``.  ``far`` may be
        ``inf`` for an infinite far plane (``"reversed"`` and ``"d3d"``).
    convention : {"gl", "d3d", "reversed"}
        ``"gl"``: OpenGL NDC z in [-1, 1], ``d = 2nf / (f + n - z (f - n))``.
        ``"d3d"``: Direct3D z in [0, 1], ``d = nf / (f - z (f - n))``.
        ``"reversed"``: reversed-Z in [0, 1] (1 at the near plane),
        ``d = nf / (n + z (f - n))``.

    Returns
    -------
    float32 ndarray
        Linear depth; values on the far plane (the cleared buffer: 1 for
        ``"gl"`` and ``"d3d"``, 0 for ``"reversed"``) and non-finite values
        become ``+inf`` (no geometry).  Finite values outside the
        convention's range ([-1, 1] or [0, 1]) are an :class:`InputError`
        (linear depth given as a depth buffer, say).

    References
    ----------
    The OpenGL and Direct3D projection matrices (OpenGL 4.6 §13.8, the
    ``D3DXMatrixPerspectiveFovRH`` documentation); reversed-Z as in
    Reed, "Depth Precision Visualized" (NVIDIA, 2015).
    """
    if convention not in CONVENTIONS:
        raise InputError(f"convention must be one of {CONVENTIONS}, got {convention!r}")
    n, f = float(near), float(far)
    if not (0.0 < n < f):
        raise InputError(f"near and far must satisfy 0 < near < far, got near={near!r}, far={far!r}")
    if convention == "gl" and not np.isfinite(f):
        raise InputError("far must be finite for the 'gl' convention")
    z = np.asarray(as_image(z, "z", ndim=2), dtype=np.float64)
    _check_buffer_range(z, convention)
    with np.errstate(divide="ignore", invalid="ignore"):
        if convention == "gl":
            d = 2.0 * n * f / (f + n - z * (f - n))
            valid = (z >= -1.0) & (z < 1.0)
        elif convention == "d3d":
            d = n / (1.0 - z) if not np.isfinite(f) else n * f / (f - z * (f - n))
            valid = (z >= 0.0) & (z < 1.0)
        else:
            d = n / z if not np.isfinite(f) else n * f / (n + z * (f - n))
            valid = (z > 0.0) & (z <= 1.0)
    return np.where(valid, d, np.inf).astype(np.float32)


#: The range of each convention's depth-buffer values.
BUFFER_RANGE = {"gl": (-1.0, 1.0), "d3d": (0.0, 1.0), "reversed": (0.0, 1.0)}


def _check_buffer_range(z: np.ndarray, convention: str) -> None:
    low, high = BUFFER_RANGE[convention]
    outside = np.isfinite(z) & ((z < low) | (z > high))
    if outside.any():
        bad = z[outside]
        raise InputError(
            f"z has {int(outside.sum())} values outside [{low:g}, {high:g}], the range of a {convention!r} depth "
            f"buffer (they span {bad.min():g} to {bad.max():g}); linear view depth needs no conversion "
            f"(--depth-kind linear)")


def range_to_depth(range_map: np.ndarray, camera: Camera) -> np.ndarray:
    """Linear view depth from a Euclidean range map (distance to the camera centre).

    Perspective: ``d = range / sqrt(1 + x^2 + y^2)`` with
    ``x = (u - cx) / fx``, ``y = (cy - v) / fy``.  An orthographic camera
    has parallel rays leaving the image plane, so the distance along them
    already *is* the depth and the map is returned as float32.

    Parameters
    ----------
    range_map : (H, W) array_like
        Distances in world units; non-finite or ``<= 0`` values mark no
        geometry and come out as ``+inf``.
    camera : Camera
        The camera that produced the map (its size must match).
    """
    r = np.asarray(as_image(range_map, "range_map", ndim=2), dtype=np.float64)
    if r.shape != camera.shape:
        raise InputError(f"range_map has shape {r.shape}, the camera is {camera.shape} (height, width)")
    if camera.is_orthographic:
        d = r
    else:
        _, directions = camera.rays()
        d = r / np.linalg.norm(directions, axis=-1)
    valid = np.isfinite(d) & (d > 0)
    return np.where(valid, d, np.inf).astype(np.float32)
